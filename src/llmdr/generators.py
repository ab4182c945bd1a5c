"""Map and instance generators: random maps, MovingAI-style warehouses, random instances."""

from __future__ import annotations

import re

import numpy as np

from llmdr.distances import neighbour_table
from llmdr.errors import InstanceError
from llmdr.grid import Grid
from llmdr.instance import Instance, validate_instance, with_default_max_steps
from llmdr.types import IntArray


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


def connected_components(grid: Grid) -> IntArray:
    """``(height, width)`` component label per free cell (-1 on obstacles), by label propagation."""
    nbr = neighbour_table(grid)[:, 1:]
    n = grid.height * grid.width
    free = ~grid.obstacles.reshape(-1)
    labels = np.where(free, np.arange(n), n)
    padded = np.append(labels, n)
    while True:
        neigh = padded[np.where(nbr >= 0, nbr, n)]
        new = np.minimum(labels, neigh.min(axis=1))
        new = np.where(free, new, n)
        # pointer jumping: follow each label once more to converge in fewer rounds
        jumped = np.where(free, new[np.minimum(new, n - 1)], n)
        if np.array_equal(jumped, labels):
            break
        labels = jumped
        padded = np.append(labels, n)
    return np.where(free, labels, -1).reshape(grid.shape)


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
