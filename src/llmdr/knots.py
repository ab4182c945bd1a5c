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

Everything here works on a *box*: the bounding box of the seeds (the core's cells and path cells)
grown by ``radius``, which holds every cell the region's BFS can reach. The box's cells get a local
neighbour table, and the knot is a MAPF problem on them (:class:`Knot`), so a knot costs time and
memory in the box's size (one BFS per knot agent), never in the map's or the fleet's; only the
knot's agents' distance fields (shared, cached by the environment) are read at the box's cells.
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
class Box:
    """A rectangle of the map as a graph of its own: its cells in local indices (row by row, so in the order of
    their flat cells), with a neighbour table that leaves the box nowhere.

    Attributes:
        cells: ``(B,)`` flat cells of the box, ascending (local index ``i`` is flat cell ``cells[i]``).
        table: ``(B, 5)`` local neighbour per action, -1 where blocked or outside the box.
        top, left, width: the box's corner and width (to map a flat cell in the box to its local index).
        map_width: the map's width.
    """

    cells: IntArray
    table: IntArray
    top: int
    left: int
    width: int
    map_width: int

    @classmethod
    def around(cls, env: Env, seeds: IntArray, radius: int) -> Box:
        """The bounding box of the flat cells ``seeds`` grown by ``radius`` (clipped to the map)."""
        w = env.width
        rows, cols = np.divmod(np.asarray(seeds, dtype=np.int64), w)
        top, left = max(int(rows.min()) - radius, 0), max(int(cols.min()) - radius, 0)
        bottom, right = min(int(rows.max()) + radius, env.grid.height - 1), min(int(cols.max()) + radius, w - 1)
        r, c = np.mgrid[top : bottom + 1, left : right + 1].reshape(2, -1)
        cells = r * w + c
        box = cls(cells, np.empty((0, 5), dtype=np.int64), top, left, right - left + 1, w)
        nbr = env.neighbours[cells]
        local = box.local(np.maximum(nbr, 0))
        return cls(cells, np.where(nbr >= 0, local, -1), top, left, box.width, w)

    def local(self, flat: IntArray) -> IntArray:
        """Local indices of flat cells (-1 for those outside the box)."""
        r, c = np.divmod(np.asarray(flat, dtype=np.int64), self.map_width)
        r, c = r - self.top, c - self.left
        inside = (r >= 0) & (c >= 0) & (c < self.width) & (r * self.width + c < len(self.cells))
        return np.where(inside, r * self.width + c, -1)


@dataclass(frozen=True)
class Knot:
    """A knot as a MAPF problem on its box's cells (local indices, see :class:`Box`).

    Attributes:
        agents: the knot agents' ids (core first).
        box: the box the problem lives in (``box.table`` is its neighbour table).
        region: ``(M,)`` local indices of the region's cells, ascending.
        blocked: ``(B,)`` True where no knot agent may go (outside the region, held agents,
            reserved cells).
        starts: ``(n,)`` local cells of ``agents`` now.
        goals: ``(n,)`` local goals, distinct.
        dist: ``(n, B)`` BFS distance to each local goal inside the region;
            :data:`~llmdr.distances.UNREACHABLE` elsewhere.
    """

    agents: tuple[int, ...]
    box: Box
    region: IntArray
    blocked: BoolArray
    starts: IntArray
    goals: IntArray
    dist: IntArray

    @property
    def cells(self) -> IntArray:
        """``(M,)`` flat cells of the region, sorted."""
        return self.box.cells[self.region]

    def flat(self, local: IntArray) -> IntArray:
        """Flat cells of local indices (e.g. a plan on the knot's problem)."""
        return self.box.cells[np.asarray(local, dtype=np.int64)]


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


def path_cells(env: Env, agent: int, length: int) -> list[int]:
    """:func:`descent` of ``agent``'s distance field from its cell, read on the box that the path cannot leave
    (the cells within ``length`` of it): flat cells."""
    start = int(env.flat_positions[agent])
    window = Box.around(env, np.array([start]), length)
    field = env.distances.rows([agent], window.cells)[0]
    local = descent(field, window.table, int(window.local(np.array([start]))[0]), length)
    return window.cells[local].tolist() if local else []


def knot_region(env: Env, core: Sequence[int], radius: int = 5, path_length: int = 24,
                max_cells: int = 400) -> tuple[Box, IntArray]:
    """The box around the core's cells and paths and the ``(B,)`` BFS level of each of its region cells from them;
    :data:`UNSEEN` elsewhere.

    Args:
        env: the environment at the knot's start.
        core: the agents the region is built around.
        radius: BFS radius around the seeds (shrunk, then the paths shortened, until the
            region has at most ``max_cells`` cells).
        path_length: cells of each core agent's shortest path to its goal taken as seeds.
        max_cells: the region's size limit.
    """
    cur = env.flat_positions
    while True:
        seeds = [int(cur[a]) for a in core]
        for a in core:
            seeds += path_cells(env, a, path_length)
        box = Box.around(env, np.asarray(seeds, dtype=np.int64), radius)
        free = box.table[:, 0] >= 0
        level = bfs_levels(box.table, box.local(np.asarray(seeds, dtype=np.int64)), free, radius)
        if int((level >= 0).sum()) <= max_cells or (radius <= 1 and path_length == 0):
            return box, level
        if radius > 1:
            radius -= 1
        else:
            path_length //= 2


def grow_knot(env: Env, core: Sequence[int], box: Box, level: IntArray, limit: int,
              exclude: Iterable[int] = ()) -> tuple[int, ...]:
    """The core plus the other agents on the map in the region, nearest first (BFS level, then id), up to ``limit``."""
    at = box.local(env.flat_positions)
    lv = np.where(at >= 0, level[np.maximum(at, 0)], UNSEEN)
    skip = set(core) | set(exclude)
    inside = [a for a in np.flatnonzero((lv >= 0) & env.active).tolist() if a not in skip]
    inside.sort(key=lambda a: (int(lv[a]), a))
    return tuple(core) + tuple(inside[: max(0, limit - len(core))])


def local_goals(env: Env, agents: Sequence[int], box: Box, open_cells: BoolArray) -> IntArray | None:
    """``(n,)`` distinct local goals (local indices of ``box``) inside ``open_cells`` (``(B,)``, see the module's step 4).

    Returns:
        The goals, or ``None`` when some agent has no reachable, unclaimed cell left.
    """
    cur = box.local(env.flat_positions[list(agents)])
    goal = box.local(env.goal_flat[list(agents)])
    true_dist = dict(zip(agents, env.distances.rows(list(agents), box.cells)))
    reach = {a: bfs_levels(box.table, cur[[i]], open_cells) >= 0 for i, a in enumerate(agents)}
    goal_of = dict(zip(agents, goal.tolist()))
    goal_inside = [a for a in agents if goal_of[a] >= 0 and reach[a][goal_of[a]]]
    start = dict(zip(agents, cur.tolist()))
    others = sorted((a for a in agents if a not in goal_inside), key=lambda a: (int(true_dist[a][start[a]]), a))
    claimed = np.zeros(len(open_cells), dtype=bool)
    chosen: dict[int, int] = {}
    for a in goal_inside:
        chosen[a] = goal_of[a]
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
    box, level = knot_region(env, core, radius, path_length, max_cells)
    agents = grow_knot(env, core, box, level, limit, exclude)
    cur = env.flat_positions
    open_cells = level >= 0
    others = np.setdiff1d(np.flatnonzero(env.active), np.asarray(agents, dtype=np.int64))  # agents that left block nothing
    _close(open_cells, box.local(cur[others]))
    _close(open_cells, box.local(np.asarray(list(reserved), dtype=np.int64)))
    starts = box.local(cur[list(agents)])
    open_cells[starts] = True
    goals = local_goals(env, agents, box, open_cells)
    if goals is None:
        return None
    dist = np.full((len(agents), len(box.cells)), UNREACHABLE, dtype=np.int64)
    for i, goal in enumerate(goals.tolist()):
        lv = bfs_levels(box.table, np.array([goal]), open_cells)
        dist[i] = np.where(lv >= 0, lv, UNREACHABLE)
    return Knot(agents, box, np.flatnonzero(level >= 0), ~open_cells, starts, goals, dist)


def _close(open_cells: BoolArray, local: IntArray) -> None:
    """Mark the local cells ``local`` (-1: outside the box, ignored) as not open."""
    open_cells[local[local >= 0]] = False
