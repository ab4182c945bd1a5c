"""Map and instance generators: random maps, MovingAI-style warehouses and corridor-heavy maps
(mazes, streets, staircases), random instances.

The corridor-heavy maps are seeded and named MovingAI-style with the seed last
(``maze-33-33-1-s0``, ``street-64-64-3-7-s0``, ``staircase-48-48-3-g3-s0``); their free cells are
always connected (:func:`largest_component` closes anything cut off).
"""

from __future__ import annotations

import re

import numpy as np

from llmdr.distances import components
from llmdr.errors import InstanceError
from llmdr.grid import Grid
from llmdr.instance import Instance, validate_instance, with_default_max_steps
from llmdr.types import BoolArray, IntArray


def random_map(height: int, width: int, density: float, seed: int = 0) -> Grid:
    """A map whose cells are blocked independently with probability ``density``."""
    if not 0.0 <= density < 1.0:
        raise ValueError(f"density must be in [0, 1), got {density}")
    rng = np.random.default_rng(seed)
    return Grid(rng.random((height, width)) < density, name=f"random-{height}-{width}-{density:g}-s{seed}")


_WAREHOUSE = re.compile(r"^warehouse-(\d+)-(\d+)-(\d+)-(\d+)-(\d+)$")


def warehouse_map(name: str = "warehouse-10-20-10-2-1") -> Grid:
    """A warehouse named like MovingAI's ``warehouse-A-B-C-D-E``.

    ``A`` columns and ``B`` rows of shelves, each shelf ``C`` cells wide and ``D`` tall,
    ``E`` free cells between shelves (and above the first and below the last row);
    side aisles of ``A * C // 4`` cells on the left and right; a wall around it all.
    ``warehouse-10-20-10-2-1`` is the 63x161 map of the paper.
    """
    m = _WAREHOUSE.match(name)
    if m is None:
        raise ValueError(f"warehouse name must look like warehouse-10-20-10-2-1, got {name!r}")
    cols, rows, shelf_w, shelf_h, gap = (int(v) for v in m.groups())
    margin = cols * shelf_w // 4
    height = 2 + 2 * gap + rows * shelf_h + (rows - 1) * gap
    width = 2 + 2 * margin + cols * shelf_w + (cols - 1) * gap
    obs = np.zeros((height, width), dtype=bool)
    obs[0, :] = obs[-1, :] = obs[:, 0] = obs[:, -1] = True
    for i in range(rows):
        r0 = 1 + gap + i * (shelf_h + gap)
        for j in range(cols):
            c0 = 1 + margin + j * (shelf_w + gap)
            obs[r0 : r0 + shelf_h, c0 : c0 + shelf_w] = True
    return Grid(obs, name=name)


def maze_map(height: int, width: int, seed: int = 0, corridor: int = 1, loops: float = 0.0) -> Grid:
    """A maze of ``corridor``-wide passages and one-wide walls, like MovingAI's ``maze-H-W-C``.

    A depth-first (recursive backtracker) spanning tree over a lattice of ``corridor`` x
    ``corridor`` rooms: every passage is a corridor, every leaf a dead end. ``loops`` opens
    that share of the remaining inner walls as well (``0``: a perfect maze, a tree).

    Args:
        height, width: the map's size (rows and columns past the last whole room stay walls).
        seed: seed of the maze.
        corridor: passage width (>= 1).
        loops: share in ``[0, 1]`` of the walls between rooms that the tree keeps closed to open.

    Returns:
        The map, named ``maze-H-W-C-sSEED`` (``-lLOOPS`` added when ``loops > 0``).
    """
    if corridor < 1 or not 0.0 <= loops <= 1.0:
        raise ValueError(f"maze needs corridor >= 1 and loops in [0, 1], got {corridor} and {loops}")
    rooms = ((height - 1) // (corridor + 1), (width - 1) // (corridor + 1))
    if min(rooms) < 1:
        raise ValueError(f"a {height}x{width} map holds no {corridor}-wide maze room")
    rng = np.random.default_rng(seed)
    obs = np.ones((height, width), dtype=bool)
    tree = _maze_tree(rng, rooms)
    closed = [e for e in _lattice_edges(rooms) if e not in tree]
    opened = [closed[i] for i in rng.permutation(len(closed))[: round(loops * len(closed))]]
    for (i, j) in np.ndindex(*rooms):
        _carve_room(obs, (i, j), (i, j), corridor)
    for a, b in [*tree, *opened]:
        _carve_room(obs, a, b, corridor)
    name = f"maze-{height}-{width}-{corridor}-s{seed}" + (f"-l{loops:g}" if loops > 0 else "")
    return Grid(obs, name=name)


Room = tuple[int, int]


def _lattice_edges(rooms: Room) -> list[tuple[Room, Room]]:
    """Every pair of 4-adjacent rooms of a ``rooms`` lattice, ``(a, b)`` with ``a < b``."""
    h, w = rooms
    return [((i, j), (i + di, j + dj)) for i in range(h) for j in range(w)
            for di, dj in ((0, 1), (1, 0)) if i + di < h and j + dj < w]


def _maze_tree(rng: np.random.Generator, rooms: Room) -> set[tuple[Room, Room]]:
    """The edges ``(a, b)``, ``a < b``, of a random depth-first spanning tree of the room lattice."""
    h, w = rooms
    seen = np.zeros(rooms, dtype=bool)
    seen[0, 0] = True
    stack: list[Room] = [(0, 0)]
    tree: set[tuple[Room, Room]] = set()
    while stack:
        i, j = stack[-1]
        nexts = [(i + di, j + dj) for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1))
                 if 0 <= i + di < h and 0 <= j + dj < w and not seen[i + di, j + dj]]
        if not nexts:
            stack.pop()
            continue
        n = nexts[int(rng.integers(len(nexts)))]
        seen[n] = True
        tree.add((min((i, j), n), max((i, j), n)))
        stack.append(n)
    return tree


def _carve_room(obs: BoolArray, a: Room, b: Room, corridor: int) -> None:
    """Free rooms ``a`` and ``b`` (4-adjacent or equal) and the wall between them."""
    step = corridor + 1
    r0, c0 = 1 + min(a[0], b[0]) * step, 1 + min(a[1], b[1]) * step
    r1, c1 = 1 + max(a[0], b[0]) * step + corridor, 1 + max(a[1], b[1]) * step + corridor
    obs[r0:r1, c0:c1] = False


def street_map(
    height: int, width: int, seed: int = 0, block: tuple[int, int] = (3, 7),
    dead_ends: float = 0.3, pockets: float = 0.5,
) -> Grid:
    """A city of walled blocks between one-wide streets, with dead-end streets and alleys.

    Street rows and columns are spaced by blocks of random size in ``block``; the street
    segments between crossings always keep a random spanning tree, and each other segment
    is cut in its middle with probability ``dead_ends`` (two dead-end stubs); with
    probability ``pockets`` a block gets a one-wide dead-end alley into it from one side.

    Args:
        height, width: the map's size (a wall all around).
        seed: seed of the layout.
        block: smallest and largest block side (>= 1).
        dead_ends: probability of cutting a segment outside the tree.
        pockets: probability of an alley per block (blocks of side >= 3 only).

    Returns:
        The map, named ``street-H-W-B0-B1-sSEED`` (``-dDEAD_ENDS-pPOCKETS`` added when not the defaults).
    """
    if not 1 <= block[0] <= block[1] or not (0 <= dead_ends <= 1 and 0 <= pockets <= 1):
        raise ValueError(f"street map needs 1 <= block[0] <= block[1] and probabilities in [0, 1], got {block}, "
                         f"{dead_ends}, {pockets}")
    rng = np.random.default_rng(seed)
    rows, cols = _street_lines(rng, height, block), _street_lines(rng, width, block)
    obs = np.ones((height, width), dtype=bool)
    obs[rows, 1:-1] = False
    obs[1:-1, cols] = False
    obs[:, 0] = obs[:, -1] = obs[0, :] = obs[-1, :] = True
    _cut_segments(rng, obs, rows, cols, dead_ends)
    _carve_alleys(rng, obs, rows, cols, pockets)
    name = f"street-{height}-{width}-{block[0]}-{block[1]}-s{seed}"
    if (dead_ends, pockets) != (0.3, 0.5):
        name += f"-d{dead_ends:g}-p{pockets:g}"
    return Grid(largest_component(obs), name=name)


def _street_lines(rng: np.random.Generator, size: int, block: tuple[int, int]) -> list[int]:
    """Street positions from 1 to at most ``size - 2``, blocks of ``block[0]..block[1]`` cells between."""
    lines = [1]
    while True:
        nxt = lines[-1] + 1 + int(rng.integers(block[0], block[1] + 1))
        if nxt > size - 2:
            return lines
        lines.append(nxt)


def _cut_segments(rng: np.random.Generator, obs: BoolArray, rows: list[int], cols: list[int], p: float) -> None:
    """Block the middle cell of each street segment outside a random spanning tree with probability ``p``."""
    rooms = (len(rows), len(cols))
    tree = _maze_tree(rng, rooms)
    for a, b in _lattice_edges(rooms):
        if (a, b) in tree or rng.random() >= p:
            continue
        (r0, c0), (r1, c1) = (rows[a[0]], cols[a[1]]), (rows[b[0]], cols[b[1]])
        if r1 - r0 + c1 - c0 >= 2:  # a segment with a cell between its crossings
            obs[(r0 + r1) // 2, (c0 + c1) // 2] = True


def _carve_alleys(rng: np.random.Generator, obs: BoolArray, rows: list[int], cols: list[int], p: float) -> None:
    """With probability ``p`` per block, a one-wide alley from its top street into it (a pocket)."""
    for r0, r1 in zip(rows, rows[1:]):
        for c0, c1 in zip(cols, cols[1:]):
            depth, span = r1 - r0 - 1, c1 - c0 - 1
            if depth < 2 or span < 3 or rng.random() >= p:
                continue
            c = int(rng.integers(c0 + 2, c1 - 1))
            obs[r0 + 1 : r0 + 1 + int(rng.integers(1, depth)), c] = False


def staircase_map(height: int, width: int, seed: int = 0, period: int = 3, gaps: int = 2) -> Grid:
    """Diagonal staircase corridors between diagonal walls.

    Cells with ``(col - row) % period == 0`` are walls (a diagonal line of cells blocks
    4-connected moves); ``period = 3`` leaves one-wide zigzag corridors, larger periods
    wider ones. Each wall line gets ``gaps`` random openings, so corridors connect to their
    neighbours; the stretches beyond the outermost openings are dead ends.

    Args:
        height, width: the map's size (a wall all around).
        seed: seed of the openings.
        period: spacing of the diagonal walls (>= 3).
        gaps: openings per wall line (>= 1).

    Returns:
        The map, named ``staircase-H-W-P-gGAPS-sSEED``.
    """
    if period < 3 or gaps < 1:
        raise ValueError(f"staircase needs period >= 3 and gaps >= 1, got {period} and {gaps}")
    rng = np.random.default_rng(seed)
    r, c = np.indices((height, width))
    diag = c - r
    obs = diag % period == 0
    for d in np.unique(diag[obs]):
        cells = np.flatnonzero((diag == d) & (r > 0) & (r < height - 1) & (c > 0) & (c < width - 1))
        if cells.size:
            obs.flat[rng.choice(cells, size=min(gaps, cells.size), replace=False)] = False
    obs[:, 0] = obs[:, -1] = obs[0, :] = obs[-1, :] = True
    return Grid(largest_component(obs), name=f"staircase-{height}-{width}-{period}-g{gaps}-s{seed}")


def largest_component(obstacles: BoolArray) -> BoolArray:
    """``obstacles`` with every free cell outside the largest connected free region blocked.

    Args:
        obstacles: ``(height, width)`` bool, True where blocked (not changed).

    Returns:
        A new ``(height, width)`` array; ties go to the region with the smallest flat index.
    """
    labels = connected_components(Grid(obstacles)).reshape(-1)
    free = labels >= 0
    if not free.any():
        return np.array(obstacles, dtype=bool)
    counts = np.bincount(labels[free], minlength=labels.size)
    return (labels != int(np.argmax(counts))).reshape(obstacles.shape)


def corridor_share(grid: Grid) -> float:
    """The share of free cells with at most two free 4-neighbours (corridor cells and dead ends).

    Returns:
        A number in ``[0, 1]`` (``0.0`` for a map without free cells).
    """
    free = ~grid.obstacles
    if not free.any():
        return 0.0
    degree = np.zeros(grid.shape, dtype=np.uint8)  # free 4-neighbours, from shifted masks (no neighbour table)
    degree[1:] += free[:-1]
    degree[:-1] += free[1:]
    degree[:, 1:] += free[:, :-1]
    degree[:, :-1] += free[:, 1:]
    return float((degree[free] <= 2).mean())


def connected_components(grid: Grid) -> IntArray:
    """``(height, width)`` component label per free cell (-1 on obstacles): the smallest flat index in its region."""
    labels = components(grid).reshape(-1)
    free = np.flatnonzero(labels)
    _, first = np.unique(labels[free], return_index=True)
    smallest = np.full(int(labels.max(initial=0)) + 1, -1, dtype=np.int64)
    smallest[labels[free[first]]] = free[first]
    return smallest[labels].reshape(grid.shape)


def random_instance(
    grid: Grid,
    num_agents: int,
    seed: int = 0,
    max_steps: int | None = None,
    name: str | None = None,
) -> Instance:
    """Distinct random starts and distinct goals, each goal in its start's connected component.

    Args:
        grid: the map.
        num_agents: team size (>= 1, at most the number of free cells).
        seed: seed of the draw (a different seed gives a different draw).
        max_steps: the step limit; ``None``: :func:`llmdr.instance.default_max_steps`
            (grows with the map and the instance's lower bound).
        name: the label (default ``MAP:Na:sSEED``).

    Returns:
        The validated instance; :class:`InstanceError` when the agents do not fit.
    """
    if num_agents < 1:
        raise InstanceError(f"{grid.name}: the number of agents must be >= 1, got {num_agents}")
    rng = np.random.default_rng(seed)
    free_count = int((~grid.obstacles).sum())
    if free_count < num_agents:
        raise InstanceError(f"{grid.name}: {num_agents} agents but only {free_count} free cells")
    starts, goals = _place(rng, connected_components(grid).reshape(-1), num_agents)
    if len(starts) < num_agents:
        raise InstanceError(f"{grid.name}: could not place {num_agents} agents with reachable goals")
    w = grid.width
    inst = Instance(
        grid,
        np.array([divmod(s, w) for s in starts]),
        np.array([divmod(g, w) for g in goals]),
        max_steps=1 if max_steps is None else max_steps,  # replaced by the default below when None
        name=name or f"{grid.name}:{num_agents}a:s{seed}",
    )
    validate_instance(inst)
    return inst if max_steps is not None else with_default_max_steps(inst)


def _place(rng: np.random.Generator, comp: IntArray, num_agents: int) -> tuple[list[int], list[int]]:
    """Up to ``num_agents`` flat (start, goal) cells: distinct starts, distinct goals, same component."""
    free = np.nonzero(comp >= 0)[0]
    goal_used = np.zeros(comp.size, dtype=bool)
    starts: list[int] = []
    goals: list[int] = []
    for s in rng.permutation(free):
        pool = free[(comp[free] == comp[s]) & ~goal_used[free]]
        if pool.size == 0:
            continue
        g = int(rng.choice(pool))
        goal_used[g] = True
        starts.append(int(s))
        goals.append(g)
        if len(starts) == num_agents:
            break
    return starts, goals
