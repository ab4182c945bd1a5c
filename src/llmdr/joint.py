"""Local joint search: an exact, bounded plan for a small knot of agents.

Some deadlocks cannot be untied by priorities alone: two agents whose goals lie in
the same one-wide corridor in the wrong order must pass each other at a junction,
which a greedy, one-step method never finds. For such recurring knots the resolver
asks this module for a joint plan of the 2-3 agents involved, searched breadth-first
over their joint configurations inside a small region, with every other agent held
fixed as an obstacle. The plan minimises the agents' summed BFS distance to their
goals at its end (ties: fewer steps).

The search runs compiled (``llmdr._lacam.joint_search``) when the extension is built;
``LLMDR_JOINT=python`` runs the NumPy twin here instead, with the same plans and the
same draws from the run's random generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType

import numpy as np

from llmdr.env import Env
from llmdr.lacam import holders
from llmdr.native import native
from llmdr.types import BoolArray, IntArray

MAX_STATES = {2: 40_000, 3: 27_000}  # joint state space at most (the region shrinks to fit), by group size
REACHED_STATES = 6_000  # the search stops after the level at which it has reached this many states


def compiled() -> bool:
    """Whether :func:`joint_plan` runs the compiled search (``llmdr._lacam``, built by ``setup.py``;
    ``LLMDR_JOINT=python`` turns it off). Both give the same plans."""
    return native("LLMDR_JOINT") is not None


def region_cells(env: Env, agents: Sequence[int], radius: int) -> IntArray:
    """Free flat cells within Manhattan ``radius`` of any of ``agents``, the cells of other agents on the
    map excluded (ascending).

    Only the bounding box of the agents' cells grown by ``radius`` is looked at.
    """
    flat, near = _box_cells(env, agents, radius)
    return flat[near <= radius]


def _box_cells(env: Env, agents: Sequence[int], radius: int) -> tuple[IntArray, IntArray]:
    """The free flat cells of the agents' bounding box grown by ``radius`` that no other agent on the map
    holds (ascending), and each one's Manhattan distance to the nearest of ``agents``."""
    h, w = env.grid.shape
    pos = env.positions[list(agents)]
    top, left = np.maximum(pos.min(axis=0) - radius, 0)
    bottom, right = np.minimum(pos.max(axis=0) + radius, (h - 1, w - 1))
    rows, cols = np.mgrid[top : bottom + 1, left : right + 1].reshape(2, -1)
    near = (np.abs(rows[:, None] - pos[None, :, 0]) + np.abs(cols[:, None] - pos[None, :, 1])).min(axis=1)
    flat = rows * w + cols
    free = ~env.grid.obstacles.reshape(-1)[flat] & ~_held_by_others(env, agents, (top, left, bottom, right))
    return flat[free], near[free]


def _held_by_others(env: Env, agents: Sequence[int], box: tuple[int, int, int, int]) -> BoolArray:
    """``(cells of box,)`` True where an agent on the map other than ``agents`` stands, the box
    ``(top, left, bottom, right)`` read row by row (an agent that left the map blocks nothing)."""
    top, left, bottom, right = box
    width = right - left + 1
    held = np.zeros((bottom - top + 1) * width, dtype=bool)
    pos = env.positions[env.active]
    inside = (pos[:, 0] >= top) & (pos[:, 0] <= bottom) & (pos[:, 1] >= left) & (pos[:, 1] <= right)
    held[(pos[inside, 0] - top) * width + pos[inside, 1] - left] = True
    own = env.positions[list(agents)]
    held[(own[:, 0] - top) * width + own[:, 1] - left] = False
    return held


def _local_table(env: Env, cells: IntArray) -> IntArray:
    """``(M, 5)`` local index of each region cell's neighbour per action, -1 outside the region or blocked
    (:func:`llmdr.lacam.holders`: a search over the region's cells, no array of the map's size)."""
    return holders(cells, env.neighbours[cells])


def _successors(states: IntArray, table: IntArray, m: int, n: int,
                ranks: Sequence[int] | None = None) -> tuple[IntArray, IntArray]:
    """All legal joint successors of ``states``: (parent state, child state) pairs.

    Built one agent at a time over the partial joint moves still legal (no shared cell, no
    swap), in the order of the joint actions with the first agent's action slowest. With
    ``ranks`` (the agents' indices in the environment), POGEMA's priority rule too: no agent
    enters the cell of a higher-indexed one that leaves it in the same step.
    """
    here = [(states // m**i) % m for i in range(n)]  # each agent's cell, per partial move
    src = states
    moved: list[IntArray] = []
    for i in range(n):
        cand = table[here[i]]  # (K, 5)
        ok = cand >= 0
        for j, cell in enumerate(moved):
            ok &= (cand != cell[:, None]) & ((cand != here[j][:, None]) | (cell != here[i])[:, None])
            if ranks is not None and ranks[j] > ranks[i]:  # i may not follow j
                ok &= (cand != here[j][:, None]) | (cell == here[j])[:, None]
            if ranks is not None and ranks[i] > ranks[j]:  # j may not follow i
                ok &= (cell != here[i])[:, None] | (cand == here[i][:, None])
        rows, cols = np.nonzero(ok)
        src = src[rows]
        here = [h[rows] for h in here]
        moved = [cell[rows] for cell in moved] + [cand[rows, cols]]
    child = moved[0]
    for i in range(1, n):
        child = child + moved[i] * m**i
    return src, child


def joint_plan(
    env: Env, agents: Sequence[int], radius: int = 10, max_depth: int = 40, patience: int = 24,
    rng: np.random.Generator | None = None, budget: int = REACHED_STATES,
) -> IntArray | None:
    """A collision-free joint plan for ``agents`` (2 or 3) inside a local region.

    Args:
        env: the environment (its current positions; other agents stay put).
        agents: the knot's agent ids.
        radius: region size around the agents (shrunk until the state space fits).
        max_depth: longest plan considered.
        patience: stop after this many levels without a better configuration.
        budget: stop after the level at which this many joint states have been reached.
        rng: picks among equally good configurations of a level (the run's seed);
            ``None`` takes the first in state order.

    Returns:
        ``(T, len(agents))`` flat cells for steps ``1..T``, or ``None`` when no plan
        improves on the current configuration.
    """
    n = len(agents)
    cells = _region(env, agents, radius) if 2 <= n <= 3 else None
    if cells is None:
        return None
    m = len(cells)
    local = np.searchsorted(cells, env.flat_positions[list(agents)])  # each agent's region cell (cells ascend)
    start = sum(int(c) * m**i for i, c in enumerate(local))
    dist = env.distances.rows(list(agents), cells).astype(np.int64)  # (n, M)
    if _cost(np.array([start]), dist, m, n)[0] <= dist.min(axis=1).sum():
        return None  # every agent already on its region cell nearest its goal: nothing to improve
    ranks = list(agents) if env.follow_lower_only else None  # POGEMA's rules: only a lower-indexed agent is followed
    parent, best = _search(start, _local_table(env, cells), dist, (max_depth, patience, budget), rng, ranks)
    if best == start:
        return None
    states = _chain(parent, start, best)
    return np.stack([cells[(states // m**i) % m] for i in range(n)], axis=1)


def _region(env: Env, agents: Sequence[int], radius: int) -> IntArray | None:
    """The region's flat cells, its radius shrunk until the joint state space fits (``None`` if it never does).

    One look at the box of the first radius: a smaller radius keeps the cells nearer than it.
    """
    n = len(agents)
    flat, near = _box_cells(env, agents, radius)
    while np.count_nonzero(near <= radius) ** n > MAX_STATES[n] and radius > 2:
        radius -= 1
    cells = flat[near <= radius]
    return cells if len(cells) ** n <= MAX_STATES[n] else None


def _search(
    start: int, table: IntArray, dist: IntArray, limits: tuple[int, int, int], rng: np.random.Generator | None,
    ranks: Sequence[int] | None = None,
) -> tuple[IntArray, int]:
    """Breadth-first search over joint states from ``start``: compiled when built, else :func:`_numpy_search`."""
    module = native("LLMDR_JOINT")
    if module is None:
        return _numpy_search(start, table, dist, limits, rng, ranks)
    return _compiled_search(module, start, table, dist, limits, rng, ranks)


def _compiled_search(
    module: ModuleType, start: int, table: IntArray, dist: IntArray, limits: tuple[int, int, int],
    rng: np.random.Generator | None, ranks: Sequence[int] | None = None,
) -> tuple[IntArray, int]:
    """:func:`_numpy_search` in C: the same parents and, drawing here as :func:`_pick_best` does (one draw
    per level that improved the best cost, in order), the same best state."""
    n, m = dist.shape
    parent = np.full(m**n, -1, dtype=np.int64)
    table64, dist64 = np.ascontiguousarray(table, dtype=np.int64), np.ascontiguousarray(dist, dtype=np.int64)
    order = None if ranks is None else np.asarray(ranks, dtype=np.int64)
    counts, ties = module.joint_search(table64, dist64, int(start), parent, *limits, order)
    picks = [0 if rng is None else int(rng.integers(k)) for k in counts]
    return parent, int(np.frombuffer(ties, dtype=np.int64)[picks[-1]]) if picks else int(start)


def _numpy_search(
    start: int, table: IntArray, dist: IntArray, limits: tuple[int, int, int], rng: np.random.Generator | None,
    ranks: Sequence[int] | None = None,
) -> tuple[IntArray, int]:
    """Breadth-first search over joint states from ``start`` (the NumPy twin of the compiled search).

    Args:
        table: ``(M, 5)`` local neighbour table; dist: ``(n, M)`` each agent's distance to its goal.
        limits: the longest plan, the patience (levels without a better state) and the budget of
            reached states (see :func:`joint_plan`).
        ranks: the agents' indices in the environment when only a lower-indexed agent may be
            followed (POGEMA's priority rule, :func:`_successors`); ``None``: any order.

    Returns:
        The parent of each reached state and the best state reached (lowest summed distance, fewest steps).
        The search stops early once the best state reaches the floor (each agent on its region cell
        nearest its goal): no later level can improve on it.
    """
    n, m = dist.shape
    max_depth, patience, budget = limits
    floor = int(dist.min(axis=1).sum())
    reached = 1
    parent = np.full(m**n, -1, dtype=np.int64)
    parent[start] = start
    frontier = np.array([start], dtype=np.int64)
    best, best_cost = start, _cost(np.array([start]), dist, m, n)[0]
    since_best = 0
    for _ in range(max_depth):
        src, dst = _successors(frontier, table, m, n, ranks)
        fresh = parent[dst] < 0
        dst, src = dst[fresh], src[fresh]
        if dst.size == 0:
            break
        parent[dst] = src  # a state reached twice: the last pair written wins (so does the compiled search)
        dst = np.flatnonzero(np.bincount(dst, minlength=m**n))
        cost = _cost(dst, dist, m, n)
        since_best += 1
        if cost.min() < best_cost:
            best, best_cost, since_best = _pick_best(dst, cost, rng), int(cost.min()), 0
            if best_cost <= floor:
                break
        reached += dst.size
        if since_best > patience or reached >= budget:
            break
        frontier = dst
    return parent, best


def _chain(parent: IntArray, start: int, end: int) -> IntArray:
    """The joint states after ``start`` on the way to ``end``, following ``parent`` links."""
    chain = [end]
    while chain[-1] != start:
        chain.append(int(parent[chain[-1]]))
    return np.array(chain[::-1][1:], dtype=np.int64)


def _cost(states: IntArray, dist: IntArray, m: int, n: int) -> IntArray:
    total: IntArray = dist[0][states % m]
    for i in range(1, n):
        total = total + dist[i][(states // m**i) % m]
    return total


def _pick_best(states: IntArray, cost: IntArray, rng: np.random.Generator | None) -> int:
    """One of the ``states`` of minimum ``cost``: the first, or a random one with ``rng``."""
    ties = np.flatnonzero(cost == cost.min())
    return int(states[ties[0] if rng is None else ties[rng.integers(len(ties))]])
