"""BFS distance fields to goals, computed level by level with numpy and cached.

A distance field for goal ``g`` is an ``(height, width)`` int32 array holding the
shortest 4-connected path length from each cell to ``g``; blocked and unreachable
cells hold :data:`UNREACHABLE`. Fields drive the shortest-path heuristic, the
lead agents' moves and the makespan lower bound.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from llmdr.grid import Grid
from llmdr.types import ACTION_DELTAS, Coord, IntArray

UNREACHABLE = np.int32(1 << 29)
Int32Array = npt.NDArray[np.int32]

_CACHE_SIZE = 4096
_cache: OrderedDict[tuple[bytes, Coord], Int32Array] = OrderedDict()


def neighbour_table(grid: Grid) -> IntArray:
    """``(height * width, 5)`` flat index of each cell's neighbour per ``Action``, -1 if blocked/off-map."""
    h, w = grid.shape
    rows, cols = np.divmod(np.arange(h * w), w)
    nr = rows[:, None] + ACTION_DELTAS[None, :, 0]
    nc = cols[:, None] + ACTION_DELTAS[None, :, 1]
    ok = (nr >= 0) & (nr < h) & (nc >= 0) & (nc < w)
    flat = np.where(ok, nr * w + nc, -1)
    free = ~grid.obstacles.reshape(-1)
    flat[ok] = np.where(free[flat[ok]], flat[ok], -1)
    flat[~free] = -1
    return flat.astype(np.int64)


def _bfs_batch(grid: Grid, goals: Sequence[Coord]) -> Int32Array:
    """``(len(goals), height, width)`` distance fields, all goals expanded together."""
    h, w = grid.shape
    n_cells = h * w
    nbr = neighbour_table(grid)[:, 1:]
    dist = np.full((len(goals), n_cells), UNREACHABLE, dtype=np.int32)
    g_idx = np.arange(len(goals), dtype=np.int64)
    cells = np.array([r * w + c for r, c in goals], dtype=np.int64)
    free = ~grid.obstacles.reshape(-1)
    keep = free[cells]
    g_idx, cells = g_idx[keep], cells[keep]
    dist[g_idx, cells] = 0
    level = 0
    while cells.size:
        level += 1
        cand = nbr[cells].reshape(-1)
        gg = np.repeat(g_idx, 4)
        ok = cand >= 0
        cand, gg = cand[ok], gg[ok]
        fresh = dist[gg, cand] == UNREACHABLE
        key = np.unique(gg[fresh] * n_cells + cand[fresh])
        g_idx, cells = np.divmod(key, n_cells)
        dist[g_idx, cells] = level
    return dist.reshape(len(goals), h, w)


def distance_fields(grid: Grid, goals: Sequence[Coord]) -> Int32Array:
    """Distance fields for several goals, ``(len(goals), height, width)``, read from the cache when present."""
    goals = [(int(r), int(c)) for r, c in goals]
    missing = [g for g in dict.fromkeys(goals) if (grid.key, g) not in _cache]
    if missing:
        for g, field_ in zip(missing, _bfs_batch(grid, missing)):
            field_.setflags(write=False)
            _cache[(grid.key, g)] = field_
    out = np.empty((len(goals), grid.height, grid.width), dtype=np.int32)
    for i, g in enumerate(goals):
        out[i] = _cache[(grid.key, g)]
        _cache.move_to_end((grid.key, g))
    while len(_cache) > _CACHE_SIZE:
        _cache.popitem(last=False)
    return out


def distance_field(grid: Grid, goal: Coord) -> Int32Array:
    """The ``(height, width)`` distance field to one goal."""
    return distance_fields(grid, [goal])[0]



class DistanceTable:
    """Distance fields of one instance's goals, looked up by agent.

    Args:
        grid: the map.
        goals: ``(num_agents, 2)`` goal cells.
    """

    def __init__(self, grid: Grid, goals: IntArray | Sequence[Coord]) -> None:
        self.grid = grid
        self.goals = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
        self.fields = distance_fields(grid, [tuple(g) for g in self.goals])  # (N, H, W)
        self._flat = self.fields.reshape(len(self.goals), -1)
        self._agents = np.arange(len(self.goals))

    def of(self, positions: IntArray) -> IntArray:
        """``(num_agents,)`` distance of each agent's position to its own goal."""
        flat = positions[:, 0] * self.grid.width + positions[:, 1]
        return self._flat[self._agents, flat].astype(np.int64)

    def after_actions(self, positions: IntArray, neighbours: IntArray) -> IntArray:
        """``(num_agents, 5)`` distance to goal after each action; blocked moves count as staying.

        Args:
            positions: ``(num_agents, 2)`` cells.
            neighbours: the grid's :func:`neighbour_table`.
        """
        flat = positions[:, 0] * self.grid.width + positions[:, 1]
        nxt = neighbours[flat]  # (N, 5)
        nxt = np.where(nxt < 0, flat[:, None], nxt)
        return self._flat[self._agents[:, None], nxt].astype(np.int64)


def weighted_distance_field(neighbours: IntArray, goal_flat: int, extra_cost: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Distance to ``goal_flat`` when entering cell ``u`` costs ``1 + extra_cost[u]``.

    A label-correcting search over the whole frontier at once (vectorised); cells that
    cannot reach the goal hold ``inf``.

    Args:
        neighbours: ``(height * width, 5)`` table from :func:`neighbour_table`.
        goal_flat: the goal's flat index.
        extra_cost: ``(height * width,)`` non-negative surcharge for entering each cell.

    Returns:
        ``(height * width,)`` float distances.
    """
    nbr = neighbours[:, 1:]
    n = nbr.shape[0]
    dist = np.full(n, np.inf)
    dist[goal_flat] = 0.0
    step_cost = 1.0 + extra_cost
    frontier = np.array([goal_flat], dtype=np.int64)
    while frontier.size:
        # cells v next to a changed cell u may improve to dist[u] + step_cost[u]
        src = np.repeat(frontier, 4)
        dst = nbr[frontier].reshape(-1)
        ok = dst >= 0
        src, dst = src[ok], dst[ok]
        cand = dist[src] + step_cost[src]
        better = cand < dist[dst]
        if not better.any():
            break
        dst, cand = dst[better], cand[better]
        order = np.lexsort((cand, dst))
        dst, cand = dst[order], cand[order]
        first = np.ones(len(dst), dtype=bool)
        first[1:] = dst[1:] != dst[:-1]
        dst, cand = dst[first], cand[first]
        dist[dst] = cand
        frontier = dst
    return dist
