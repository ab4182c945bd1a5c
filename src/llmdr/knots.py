"""Knots: a recurring deadlock cut out as a small MAPF problem for a complete planner.

When strategized PIBT and the local joint search (:mod:`llmdr.joint`) do not untie a
recurring deadlock, the resolver hands it to LaCAM (:mod:`llmdr.lacam`) as a *knot*:

1. the **core**: the group's members (with their close neighbours, see
   :func:`llmdr.strategies.knot_agents`);
2. the **region**: free cells within BFS ``radius`` of the core's cells and of the first
   ``path_length`` cells of each core agent's shortest path to its goal (shrunk until it
   has at most ``max_cells`` cells), so the knot can be untied on the way to the goals;
3. the **knot agents**: the core plus the other agents standing in the region, nearest
   first (BFS level from the core's cells and paths), up to ``limit``; agents in the
   region beyond the limit are *held*: their cells are blocked, as are the cells of
   moves already fixed for other agents (``reserved``) and every cell outside the region;
4. each knot agent's **local goal**: its goal when that lies in the region and can be
   reached there, else the reachable, unclaimed region cell nearest its goal (by its
   true BFS distance); agents whose goal is in the region claim first, then the others,
   nearest to their goal first, so local goals are distinct;
5. **distances** for the planner: a BFS inside the region (blocked cells excluded) from
   each local goal.

Everything here costs time in the region's size (one BFS per knot agent), never in the
fleet's, except one pass over the map's cells to build the blocked mask.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from llmdr.distances import UNREACHABLE
from llmdr.env import Env
from llmdr.native import native
from llmdr.types import BoolArray, IntArray

UNSEEN = -1


@dataclass(frozen=True)
class Knot:
    """A knot as a MAPF problem in flat cells of the whole map.

    Attributes:
        agents: the knot agents' ids (core first).
        cells: ``(M,)`` flat cells of the region, sorted.
        blocked: ``(num_cells,)`` True where no knot agent may go (outside the region,
            held agents, reserved cells).
        starts: ``(n,)`` current flat cells of ``agents``.
        goals: ``(n,)`` local goals, distinct.
        dist: ``(n, num_cells)`` BFS distance to each local goal inside the region;
            :data:`~llmdr.distances.UNREACHABLE` elsewhere.
    """

    agents: tuple[int, ...]
    cells: IntArray
    blocked: BoolArray
    starts: IntArray
    goals: IntArray
    dist: IntArray


def bfs_levels(neighbours: IntArray, sources: IntArray, allowed: BoolArray, radius: int | None = None) -> IntArray:
    """Multi-source BFS over the cells where ``allowed`` holds.

    Args:
        neighbours: ``(num_cells, 5)`` flat neighbour table (-1 blocked).
        sources: flat cells at level 0 (those not allowed are ignored).
        allowed: ``(num_cells,)`` cells the search may enter.
        radius: the last level expanded to; ``None``: no limit.

    Returns:
        ``(num_cells,)`` level of each reached cell, :data:`UNSEEN` elsewhere. The work is
        proportional to the cells reached (plus one array of the map's size). Compiled when built
        (``LLMDR_BFS=python``: this NumPy search).
    """
    module = native("LLMDR_BFS")
    if module is not None:
        out = np.empty(len(neighbours), dtype=np.int64)
        module.bfs_levels(np.ascontiguousarray(neighbours, dtype=np.int64), np.ascontiguousarray(sources, dtype=np.int64),
                          np.ascontiguousarray(allowed, dtype=bool), -1 if radius is None else int(radius), out)
        return out
    level = np.full(len(neighbours), UNSEEN, dtype=np.int64)
    frontier = np.unique(sources[allowed[sources]])
    level[frontier] = 0
    depth = 0
    while frontier.size and (radius is None or depth < radius):
        depth += 1
        nxt = neighbours[frontier, 1:].reshape(-1)
        nxt = nxt[nxt >= 0]
        nxt = np.unique(nxt[allowed[nxt] & (level[nxt] == UNSEEN)])
        level[nxt] = depth
        frontier = nxt
    return level


def descent(field: IntArray, neighbours: IntArray, start: int, length: int) -> list[int]:
    """The first ``length`` cells after ``start`` on a shortest path down the distance ``field``."""
    path, cell = [], start
    for _ in range(length):
        nxt = neighbours[cell, 1:]
        nxt = nxt[nxt >= 0]
        if nxt.size == 0 or field[cell] == 0:
            break
        best = int(nxt[np.argmin(field[nxt])])
        if field[best] >= field[cell]:
            break
        path.append(best)
        cell = best
    return path


def knot_region(env: Env, core: Sequence[int], radius: int = 5, path_length: int = 24,
                max_cells: int = 400) -> IntArray:
    """``(num_cells,)`` BFS level of each region cell from the core's cells and paths; :data:`UNSEEN` outside.

    Args:
        env: the environment at the knot's start.
        core: the agents the region is built around.
        radius: BFS radius around the seeds (shrunk, then the paths shortened, until the
            region has at most ``max_cells`` cells).
        path_length: cells of each core agent's shortest path to its goal taken as seeds.
        max_cells: the region's size limit.
    """
    free = env.neighbours[:, 0] >= 0
    cur = env.flat_positions
    while True:
        seeds = [int(cur[a]) for a in core]
        for a in core:
            seeds += descent(env.distances.rows([a])[0], env.neighbours, int(cur[a]), path_length)
        level = bfs_levels(env.neighbours, np.asarray(seeds, dtype=np.int64), free, radius)
        if int((level >= 0).sum()) <= max_cells or (radius <= 1 and path_length == 0):
            return level
        if radius > 1:
            radius -= 1
        else:
            path_length //= 2


def grow_knot(env: Env, core: Sequence[int], level: IntArray, limit: int, exclude: Iterable[int] = ()) -> tuple[int, ...]:
    """The core plus the other agents on the map in the region, nearest first (BFS level, then id), up to ``limit``."""
    cur = env.flat_positions
    skip = set(core) | set(exclude)
    inside = [a for a in np.flatnonzero((level[cur] >= 0) & env.active).tolist() if a not in skip]
    inside.sort(key=lambda a: (int(level[cur[a]]), a))
    return tuple(core) + tuple(inside[: max(0, limit - len(core))])


def local_goals(env: Env, agents: Sequence[int], open_cells: BoolArray) -> IntArray | None:
    """``(n,)`` distinct local goals inside ``open_cells`` (see the module's step 4).

    Returns:
        The goals, or ``None`` when some agent has no reachable, unclaimed cell left.
    """
    cur = env.flat_positions
    true_dist = dict(zip(agents, env.distances.rows(list(agents))))
    reach = {a: bfs_levels(env.neighbours, cur[[a]], open_cells) >= 0 for a in agents}
    goal_inside = [a for a in agents if reach[a][env.goal_flat[a]]]
    others = sorted((a for a in agents if a not in goal_inside), key=lambda a: (int(true_dist[a][cur[a]]), a))
    claimed = np.zeros(len(open_cells), dtype=bool)
    chosen: dict[int, int] = {}
    for a in goal_inside:
        chosen[a] = int(env.goal_flat[a])
        claimed[chosen[a]] = True
    for a in others:
        options = np.flatnonzero(reach[a] & ~claimed)
        if options.size == 0:
            return None
        chosen[a] = int(options[np.argmin(true_dist[a][options])])  # ties: the lowest flat cell
        claimed[chosen[a]] = True
    return np.array([chosen[a] for a in agents], dtype=np.int64)


def make_knot(env: Env, core: Sequence[int], limit: int = 10, reserved: Iterable[int] = (),
              exclude: Iterable[int] = (), radius: int = 5, path_length: int = 24, max_cells: int = 400) -> Knot | None:
    """Cut the knot around ``core`` out of the current state (see the module's docstring).

    Args:
        env: the environment at the knot's start.
        core: the deadlocked agents (and their close neighbours).
        limit: knot agents at most (the core is kept whole even when larger).
        reserved: flat cells no knot agent may enter (e.g. every cell of moves already
            fixed for other agents).
        exclude: agents that may not join the knot (e.g. agents with fixed moves).
        radius, path_length, max_cells: the region, see :func:`knot_region`.

    Returns:
        The knot, or ``None`` when its agents cannot all be given a local goal.
    """
    level = knot_region(env, core, radius, path_length, max_cells)
    agents = grow_knot(env, core, level, limit, exclude)
    cur = env.flat_positions
    open_cells = level >= 0
    others = np.setdiff1d(np.flatnonzero(env.active), np.asarray(agents, dtype=np.int64))  # agents that left block nothing
    open_cells[cur[others]] = False
    open_cells[np.asarray(list(reserved), dtype=np.int64)] = False
    open_cells[cur[list(agents)]] = True
    goals = local_goals(env, agents, open_cells)
    if goals is None:
        return None
    dist = np.full((len(agents), env.num_cells), UNREACHABLE, dtype=np.int64)
    for i, goal in enumerate(goals.tolist()):
        lv = bfs_levels(env.neighbours, np.array([goal]), open_cells)
        dist[i] = np.where(lv >= 0, lv, UNREACHABLE)
    return Knot(agents, np.flatnonzero(level >= 0), ~open_cells, cur[list(agents)].copy(), goals, dist)
