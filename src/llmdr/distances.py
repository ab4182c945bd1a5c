"""Distance fields to goals: breadth-first search with ``scipy.sparse.csgraph``, lazy tables, a byte-bounded cache.

A distance field for goal ``g`` is an ``(height, width)`` int32 array holding the
shortest 4-connected path length from each cell to ``g``; blocked and unreachable
cells hold :data:`UNREACHABLE`. Fields drive the shortest-path heuristic, the
lead agents' moves and the makespan lower bound.

* :func:`components` labels a map's connected free regions once (``scipy.ndimage.label``);
  a goal is reachable from a start iff both carry the same label, so validating an
  instance needs no field at all.
* A :class:`DistanceTable` holds one field per agent and computes them lazily, on first
  use, for all agents a lookup needs at once. Small tables store int32; a table larger
  than 64 MB stores uint16 (half the memory) as long as every distance fits, and widens
  to int32 when one does not.
* :func:`distance_table` returns the table of ``(grid, goals)`` from a module-level LRU
  cache bounded in bytes: at most ``LLMDR_DISTANCE_CACHE_MB`` megabytes (default 256,
  or :func:`set_distance_cache_mb`) of tables, plus the table used last when that one
  alone is larger (it is the one an episode is using; :func:`clear_distance_cache` drops
  it). ``0`` turns the cache off. The environment, :func:`llmdr.instance.lower_bound`
  and :func:`distance_fields` share these tables, so one episode computes each field once.
"""

from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse import csgraph

from llmdr.errors import InstanceError
from llmdr.grid import Grid
from llmdr.native import native
from llmdr.types import ACTION_DELTAS, Coord, IntArray

UNREACHABLE = np.int32(1 << 29)
Int32Array = npt.NDArray[np.int32]

CACHE_ENV = "LLMDR_DISTANCE_CACHE_MB"
DEFAULT_CACHE_MB = 256.0
COMPACT_BYTES = 64 << 20  # an int32 table above this size is stored as uint16 instead

_FAR16 = np.uint16(65535)  # "unreachable" in a uint16 table; real distances stay below it
_GRIDS_KEPT = 4  # maps whose component labels and adjacency stay cached
_WIDE_LEVEL = 64  # BFS levels averaging fewer cells than this are written vectorised


def neighbour_table(grid: Grid) -> IntArray:
    """``(height * width, 5)`` flat index of each cell's neighbour per ``Action``, -1 if blocked/off-map."""
    return _neighbours(grid, np.int64)


def action_cells(neighbours: IntArray, flat: IntArray) -> IntArray:
    """``(n, 5)`` the flat cell after each ``Action`` from each of the flat cells ``flat`` (a blocked move: the cell
    itself), off a :func:`neighbour_table`."""
    nxt = neighbours[flat]
    return np.where(nxt < 0, flat[:, None], nxt)


def _neighbours(grid: Grid, dtype: type[np.signedinteger]) -> npt.NDArray[np.signedinteger]:
    """The neighbour table in ``dtype``, built one action at a time (no ``(cells, 5)`` temporaries)."""
    h, w = grid.shape
    free = ~grid.obstacles
    idx = np.arange(h * w, dtype=dtype).reshape(h, w)
    out = np.full((h, w, len(ACTION_DELTAS)), -1, dtype=dtype)
    for a, (dr, dc) in enumerate(ACTION_DELTAS.tolist()):
        src = (slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc)))
        dst = (slice(max(0, dr), h - max(0, -dr)), slice(max(0, dc), w - max(0, -dc)))
        np.copyto(out[src + (a,)], idx[dst], where=free[src] & free[dst])  # no (h, w) temporaries
    return out.reshape(h * w, len(ACTION_DELTAS))


# -- per-map structures: component labels and the adjacency graph ------------------------


@dataclass
class _MapData:
    labels: Int32Array | None = None  # (height, width): 0 on obstacles, 1.. per connected region
    graph: sp.csr_matrix | None = None  # (cells, cells) 4-connected adjacency of free cells
    blocked: npt.NDArray[np.uint8] | None = None  # (cells,) 1 on obstacles, for the compiled BFS


_maps: OrderedDict[bytes, _MapData] = OrderedDict()


def _map_data(grid: Grid) -> _MapData:
    """The cached per-map record of ``grid`` (the last :data:`_GRIDS_KEPT` maps are kept)."""
    data = _maps.get(grid.key)
    if data is None:
        data = _maps[grid.key] = _MapData()
        while len(_maps) > _GRIDS_KEPT:
            _maps.popitem(last=False)
    _maps.move_to_end(grid.key)
    return data


def components(grid: Grid) -> Int32Array:
    """``(height, width)`` label of each cell's connected free region (4-connected): 0 on obstacles, else 1..k.

    Two free cells are connected iff their labels are equal. One ``scipy.ndimage.label``
    pass per map, cached by :attr:`Grid.key`; the returned array is read-only.
    """
    data = _map_data(grid)
    if data.labels is None:
        labels, _ = ndimage.label(~grid.obstacles)
        labels = labels.astype(np.int32, copy=False)
        labels.setflags(write=False)
        data.labels = labels
    return data.labels


def grid_graph(grid: Grid) -> sp.csr_matrix:
    """The ``(cells, cells)`` sparse adjacency of the map's free cells (flat ``row * width + col``), cached per map.

    The edge weights are a broadcast constant 1 (only the structure is used: breadth-first
    search), so the graph costs its int32 ``indices`` and ``indptr`` only.
    """
    data = _map_data(grid)
    if data.graph is None:
        nbr = _neighbours(grid, np.int32)[:, 1:]
        ok = nbr >= 0
        indptr = np.zeros(len(nbr) + 1, dtype=np.int32)
        np.cumsum(ok.sum(axis=1), out=indptr[1:])
        indices = nbr[ok]
        ones = np.broadcast_to(np.float64(1.0), indices.shape)
        data.graph = sp.csr_matrix((ones, indices, indptr), shape=(len(nbr), len(nbr)))
    return data.graph


# -- one field -------------------------------------------------------------------------


def _fill_row(row: npt.NDArray[np.integer], grid: Grid, graph: sp.csr_matrix | None, goal: int) -> int:
    """Write the field of flat cell ``goal`` into ``row`` (int32 or uint16).

    Returns:
        The largest distance; one at least the row's "far" value (65535 in a uint16 row)
        means the field did not fit and ``row`` is incomplete.
    """
    far = int(UNREACHABLE if row.dtype == np.int32 else _FAR16)
    row.fill(far)
    if grid.obstacles.reshape(-1)[goal]:
        return 0
    compiled_bfs = native("LLMDR_BFS")
    if compiled_bfs is not None:
        return int(compiled_bfs.bfs_grid(_blocked_bytes(grid), grid.width, goal, row, far))
    graph = grid_graph(grid) if graph is None else graph
    order, pred = csgraph.breadth_first_order(graph, goal, directed=True, return_predecessors=True)
    row[goal] = 0
    if _deeper_than(order, pred, order.size // _WIDE_LEVEL):
        return _write_levels_vectorised(row, order, pred, far)
    return _write_levels_probed(row, order, pred, far)


def _blocked_bytes(grid: Grid) -> npt.NDArray[np.uint8]:
    """The map's ``(cells,)`` uint8 blocked-cell mask, cached per map (for the compiled BFS)."""
    data = _map_data(grid)
    if data.blocked is None:
        data.blocked = np.ascontiguousarray(grid.obstacles.reshape(-1), dtype=np.uint8)
    return data.blocked


def _deeper_than(order: Int32Array, pred: Int32Array, limit: int) -> bool:
    """True when the last node BFS visited lies more than ``limit`` edges from the source (thin levels)."""
    p = pred.data
    v, steps = int(order[-1]), 0
    while p[v] >= 0:
        v, steps = p[v], steps + 1
        if steps > limit:
            return True
    return False


def _write_levels_vectorised(row: npt.NDArray[np.integer], order: Int32Array, pred: Int32Array, far: int) -> int:
    """Write BFS depths into ``row`` from the parents' queue positions (for many thin levels, e.g. mazes).

    ``order`` is a FIFO queue, so the parents' positions are non-decreasing and level
    ``k + 1`` starts right after the children of every node before level ``k``'s start.
    Returns the largest depth (nothing is written when it reaches ``far``).
    """
    m = order.size
    pos = np.empty(row.size, dtype=np.int32)
    pos[order] = np.arange(m, dtype=np.int32)
    before = np.cumsum(np.bincount(pos[pred[order[1:]]], minlength=m)).data  # children of positions <= j
    starts = [0]
    nxt = 1
    while nxt < m:
        starts.append(nxt)
        nxt = 1 + before[nxt - 1]
    top = len(starts) - 1
    if top < far:
        row[order] = np.repeat(np.arange(top + 1, dtype=row.dtype), np.diff([*starts, m]))
    return top


def _write_levels_probed(row: npt.NDArray[np.integer], order: Int32Array, pred: Int32Array, far: int) -> int:
    """Write BFS depths into ``row`` level by level (for few wide levels: open maps).

    ``order`` lists the nodes level after level, so level ``k + 1`` is the run after
    level ``k`` whose parents have depth ``k``: its end is found by galloping from the
    previous level's size, then bisecting (a few scalar probes per level). Returns the
    last depth written (it stops when the next one would reach ``far``).
    """
    m = order.size
    o, p, d = order.data, pred.data, row.data
    lo, k, size = 1, 0, 1
    while lo < m:
        if k + 1 >= far:
            return k + 1
        a, b = _gallop(o, p, d, k, lo, min(lo + size, m), m)
        while b - a > 1:
            mid = (a + b) >> 1
            a, b = (mid, b) if d[p[o[mid]]] == k else (a, mid)
        k += 1
        row[order[lo:b]] = k
        size, lo = b - lo, b
    return k


def _gallop(o: memoryview, p: memoryview, d: memoryview, k: int, lo: int, guess: int, m: int) -> tuple[int, int]:
    """``(a, b)``: position ``a`` inside the level starting at ``lo`` (parent at depth ``k``), ``b`` past it or ``m``."""
    step = 1
    if guess < m and d[p[o[guess]]] == k:
        a, b = guess, guess + 1
        while b < m and d[p[o[b]]] == k:
            a, step = b, step * 2
            b = a + step
        return a, min(b, m)
    b, a = guess, guess - 1
    while a > lo and d[p[o[a]]] != k:
        b, step = a, step * 2
        a = b - step
    return max(a, lo), b


# -- the lazy table --------------------------------------------------------------------


class DistanceTable:
    """Distance fields of one instance's goals, looked up by agent, computed on first use.

    Args:
        grid: the map.
        goals: ``(num_agents, 2)`` goal cells.
        compact: store uint16 (``True``), int32 (``False``) or decide by size (``None``:
            uint16 when the int32 table would exceed :data:`COMPACT_BYTES`); a uint16
            table widens to int32 by itself when a distance reaches 65535.

    Attributes:
        grid, goals: as given (``goals`` read-only int64).
        goal_flat: ``(num_agents,)`` flat goal cells.
    """

    def __init__(self, grid: Grid, goals: IntArray | Sequence[Coord], compact: bool | None = None) -> None:
        self.grid = grid
        self.goals = np.array(goals, dtype=np.int64).reshape(-1, 2)
        self.goals.setflags(write=False)
        self._check_goals()
        self.goal_flat = self.goals[:, 0] * grid.width + self.goals[:, 1]
        n, cells = len(self.goals), grid.height * grid.width
        if compact is None:
            compact = n * cells * 4 > COMPACT_BYTES
        self._store: npt.NDArray[np.integer] = np.empty((n, cells), dtype=np.uint16 if compact else np.int32)
        self._ready = np.zeros(n, dtype=bool)
        self._complete = n == 0
        self._wide: Int32Array | None = None  # int32 copy of a uint16 store, made for ``rows()``
        self._agents = np.arange(n)

    def _check_goals(self) -> None:
        inside = (self.goals >= 0).all(axis=1) & (self.goals[:, 0] < self.grid.height) & (self.goals[:, 1] < self.grid.width)
        if not inside.all():
            i = int(np.flatnonzero(~inside)[0])
            raise InstanceError(f"{self.grid.name}: goal {self.goals[i].tolist()} is outside the {self.grid.height}x{self.grid.width} map")

    @property
    def num_agents(self) -> int:
        return len(self.goals)

    @property
    def nbytes(self) -> int:
        """Bytes held by the table's fields."""
        return int(self._store.nbytes) + (int(self._wide.nbytes) if self._wide is not None else 0)

    @property
    def computed(self) -> int:
        """How many agents' fields have been computed so far."""
        return int(self._ready.sum())

    def ensure(self, agents: IntArray | Sequence[int] | None = None) -> None:
        """Compute the fields of ``agents`` (default: all) that are not computed yet, in one batch."""
        if self._complete:
            return
        want = self._agents if agents is None else np.unique(np.asarray(agents, dtype=np.int64))
        missing = want[~self._ready[want]]
        if missing.size:
            self._compute(missing)
        self._complete = bool(self._ready.all())

    def _compute(self, rows: IntArray) -> None:
        """BFS once per distinct goal among ``rows``; a row sharing a goal copies the first one."""
        graph = None if native("LLMDR_BFS") is not None else grid_graph(self.grid)  # the compiled BFS reads the grid itself
        first: dict[int, int] = {}
        for r in rows.tolist():
            g = int(self.goal_flat[r])
            if g in first:
                self._store[r] = self._store[first[g]]
            else:
                self._fill(r, graph, g)
                first[g] = r
            self._ready[r] = True

    def _fill(self, r: int, graph: sp.csr_matrix | None, goal: int) -> None:
        top = _fill_row(self._store[r], self.grid, graph, goal)
        if top >= int(_FAR16) and self._store.dtype == np.uint16:
            self._widen()
            _fill_row(self._store[r], self.grid, graph, goal)

    def _widen(self) -> None:
        """Switch a uint16 store to int32 (a distance reached 65535)."""
        wide = self._store.astype(np.int32)
        wide[self._store == _FAR16] = UNREACHABLE
        self._store, self._wide = wide, None

    def _read(self, rows: IntArray, cells: IntArray) -> IntArray:
        """int64 ``store[rows, cells]`` (broadcast), :data:`UNREACHABLE` where unreachable."""
        v = self._store[rows, cells]
        out = v.astype(np.int64)
        if self._store.dtype == np.uint16:
            out[v == _FAR16] = UNREACHABLE
        return out

    def rows(self, agents: IntArray | Sequence[int] | None = None,
             cells: IntArray | Sequence[int] | None = None) -> Int32Array:
        """The int32 fields of ``agents``, computed first where needed; :data:`UNREACHABLE` where unreachable.

        Args:
            agents: agent indices (repeats allowed); ``None``: every agent, in order.
            cells: flat cells to keep (default: all).

        Returns:
            ``(len(agents), height * width)`` (or ``(len(agents), len(cells))``), a new array;
            ``rows()`` without arguments is the whole table, read-only (no copy when the
            table stores int32; a uint16 table makes the int32 copy once and keeps it).
        """
        if agents is None and cells is None:
            return self._whole()
        idx = self._agents if agents is None else np.asarray(agents, dtype=np.int64).reshape(-1)
        self.ensure(idx)
        if cells is None:
            block = self._store[idx]
        else:
            block = self._store[idx[:, None], np.asarray(cells, dtype=np.int64).reshape(1, -1)]
        out = block.astype(np.int32)
        if self._store.dtype == np.uint16:
            out[block == _FAR16] = UNREACHABLE
        return out

    def stored(self) -> tuple[npt.NDArray[np.integer], int]:
        """Every agent's field as the table stores it, without a copy: a read-only ``(num_agents, height * width)``
        uint16 or int32 view, and the value from which on a cell is unreachable (65535, or :data:`UNREACHABLE`)."""
        self.ensure()
        view = self._store.view()
        view.setflags(write=False)
        return view, int(_FAR16) if self._store.dtype == np.uint16 else int(UNREACHABLE)

    def _whole(self) -> Int32Array:
        """The read-only ``(num_agents, height * width)`` int32 table (see :meth:`rows`)."""
        self.ensure()
        if self._store.dtype == np.int32:
            view = np.asarray(self._store, dtype=np.int32).view()  # no copy: already int32
        else:
            if self._wide is None:
                self._wide = self.rows(self._agents)
            view = self._wide.view()
        view.setflags(write=False)
        return view

    @property
    def _flat(self) -> Int32Array:
        """``rows()``: kept for callers written before :meth:`rows` (``env.distances._flat[a, cells]``)."""
        return self._whole()

    @property
    def fields(self) -> Int32Array:
        """``(num_agents, height, width)`` int32 fields of every agent, read-only (``rows()`` reshaped)."""
        return self._flat.reshape(self.num_agents, self.grid.height, self.grid.width)

    def of(self, positions: IntArray) -> IntArray:
        """``(num_agents,)`` distance of each agent's position to its own goal."""
        self.ensure()
        flat = positions[:, 0] * self.grid.width + positions[:, 1]
        return self._read(self._agents, flat)

    def after_actions(self, positions: IntArray, neighbours: IntArray) -> IntArray:
        """``(num_agents, 5)`` distance to goal after each action; blocked moves count as staying.

        Args:
            positions: ``(num_agents, 2)`` cells.
            neighbours: the grid's :func:`neighbour_table`.
        """
        return self.at_next(action_cells(neighbours, positions[:, 0] * self.grid.width + positions[:, 1]))

    def at_next(self, nxt: IntArray) -> IntArray:
        """``(num_agents, k)`` distance of each agent to its goal from each of its flat cells ``nxt`` (row ``i``:
        agent ``i``'s cells, e.g. its cell after each action, blocked moves as its own cell)."""
        self.ensure()
        return self._read(self._agents[:, None], nxt)


# -- the shared cache ------------------------------------------------------------------


@dataclass(frozen=True)
class CacheInfo:
    """What the distance cache holds: ``tables`` entries of ``bytes`` in all, under ``budget_bytes``."""

    tables: int
    bytes: int
    budget_bytes: int


_tables: OrderedDict[bytes, DistanceTable] = OrderedDict()
_budget_mb: float | None = None  # None: read LLMDR_DISTANCE_CACHE_MB (default 256)


def set_distance_cache_mb(megabytes: float | None) -> None:
    """Set the distance cache's budget in megabytes (``0`` turns it off; ``None``: back to ``$LLMDR_DISTANCE_CACHE_MB`` or 256)."""
    global _budget_mb
    if megabytes is not None and not megabytes >= 0:
        raise ValueError(f"the distance cache budget must be >= 0 megabytes, got {megabytes!r}")
    _budget_mb = None if megabytes is None else float(megabytes)
    _trim()


def distance_cache_budget() -> int:
    """The cache budget in bytes: :func:`set_distance_cache_mb`, else ``$LLMDR_DISTANCE_CACHE_MB``, else 256 MB."""
    mb = _budget_mb
    if mb is None:
        raw = os.environ.get(CACHE_ENV, "").strip()
        try:
            mb = float(raw) if raw else DEFAULT_CACHE_MB
        except ValueError:
            raise ValueError(f"{CACHE_ENV} must be a number of megabytes, got {raw!r}") from None
        if not mb >= 0:
            raise ValueError(f"{CACHE_ENV} must be >= 0 megabytes, got {raw!r}")
    return int(mb * (1 << 20))


def distance_cache_info() -> CacheInfo:
    """The number of cached tables, their bytes and the budget."""
    return CacheInfo(len(_tables), sum(t.nbytes for t in _tables.values()), distance_cache_budget())


def clear_distance_cache() -> None:
    """Drop every cached table and every cached map structure (labels, adjacency)."""
    _tables.clear()
    _maps.clear()


def _trim() -> None:
    """Evict least recently used tables until the rest fit the budget (the newest one always stays unless it is 0)."""
    budget = distance_cache_budget()
    if budget == 0:
        _tables.clear()
        return
    total = sum(t.nbytes for t in _tables.values())
    while len(_tables) > 1 and total > budget:
        _, old = _tables.popitem(last=False)
        total -= old.nbytes


def distance_table(grid: Grid, goals: IntArray | Sequence[Coord]) -> DistanceTable:
    """The shared lazy :class:`DistanceTable` of ``goals`` on ``grid``, from the cache (created on a miss).

    Args:
        grid: the map.
        goals: ``(num_agents, 2)`` goal cells.

    Returns:
        The table (do not modify it: other callers share it).
    """
    arr = np.ascontiguousarray(np.asarray(goals, dtype=np.int64).reshape(-1, 2))
    key = hashlib.sha1(grid.key + arr.tobytes()).digest()
    table = _tables.get(key)
    if table is None:
        table = DistanceTable(grid, arr)
        _tables[key] = table
    _tables.move_to_end(key)
    _trim()
    return table


def distance_fields(grid: Grid, goals: Sequence[Coord] | IntArray) -> Int32Array:
    """Distance fields for several goals, ``(len(goals), height, width)`` int32, a new array (cached tables)."""
    table = distance_table(grid, goals)
    return table.rows(table._agents).reshape(table.num_agents, grid.height, grid.width)


def distance_field(grid: Grid, goal: Coord) -> Int32Array:
    """The ``(height, width)`` distance field to one goal."""
    return distance_fields(grid, [goal])[0]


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
