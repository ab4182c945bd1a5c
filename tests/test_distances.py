"""Distance fields (csgraph BFS), the lazy DistanceTable, the byte-bounded cache, validation by components."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import numpy as np
import pytest

from llmdr import distances
from llmdr.distances import (
    UNREACHABLE,
    DistanceTable,
    clear_distance_cache,
    components,
    distance_cache_budget,
    distance_cache_info,
    distance_fields,
    distance_table,
    set_distance_cache_mb,
)
from llmdr.env import Env
from llmdr.generators import connected_components, maze_map, random_map
from llmdr.grid import Grid
from llmdr.instance import lower_bound, make_instance
from llmdr.types import Coord


@pytest.fixture(autouse=True)
def _fresh_cache() -> Iterator[None]:
    """Every test starts and ends with an empty cache at the default budget."""
    set_distance_cache_mb(None)
    clear_distance_cache()
    yield
    set_distance_cache_mb(None)
    clear_distance_cache()


def plain_bfs(grid: Grid, goal: Coord) -> np.ndarray:
    """The reference: a textbook queue BFS, UNREACHABLE on obstacles and cut-off cells."""
    ref = np.full(grid.shape, UNREACHABLE, dtype=np.int32)
    if not grid.is_free(goal):
        return ref
    ref[goal] = 0
    queue = deque([goal])
    while queue:
        r, c = queue.popleft()
        for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if grid.is_free(n) and ref[n] == UNREACHABLE:
                ref[n] = ref[r, c] + 1
                queue.append(n)
    return ref


def serpentine(corridors: int, width: int) -> Grid:
    """One-wide rows joined at alternating ends: a single path ``corridors * width + corridors - 1`` cells long."""
    obs = np.zeros((2 * corridors - 1, width), dtype=bool)
    for k in range(corridors - 1):
        obs[2 * k + 1, :] = True
        obs[2 * k + 1, width - 1 if k % 2 == 0 else 0] = False
    return Grid(obs, name=f"serpentine-{corridors}x{width}")


def some_goals(grid: Grid, k: int, seed: int = 0) -> list[Coord]:
    free = np.argwhere(~grid.obstacles)
    picks = np.random.default_rng(seed).choice(len(free), size=min(k, len(free)), replace=False)
    return [(int(r), int(c)) for r, c in free[picks]]


def agents_in_one_region(grid: Grid, k: int, seed: int = 0) -> tuple[list[Coord], list[Coord]]:
    """``k`` distinct starts and ``k`` distinct goals, all in the largest connected region."""
    labels = components(grid)
    cells = np.argwhere(labels == np.bincount(labels[labels > 0]).argmax())
    picks = np.random.default_rng(seed).choice(len(cells), size=2 * k, replace=False)
    chosen = [(int(r), int(c)) for r, c in cells[picks]]
    return chosen[:k], chosen[k:]


MAPS = [random_map(23, 31, 0.3, seed=1), random_map(40, 40, 0.45, seed=2), maze_map(21, 21, seed=3),
        maze_map(25, 25, seed=1, corridor=2, loops=0.2)]


@pytest.mark.parametrize("grid", MAPS, ids=lambda g: g.name)
@pytest.mark.parametrize("levels", ["auto", "probed", "vectorised"])
@pytest.mark.parametrize("compact", [False, True])
def test_fields_equal_a_plain_bfs(grid: Grid, levels: str, compact: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Random maps (with cut-off pockets) and mazes, both ways of writing levels, int32 and uint16 tables."""
    if levels != "auto":
        monkeypatch.setattr(distances, "_deeper_than", lambda *_: levels == "vectorised")
    goals = [*some_goals(grid, 6), tuple(int(v) for v in np.argwhere(grid.obstacles)[0])]  # the last on an obstacle
    fields = DistanceTable(grid, goals, compact=compact).fields
    assert fields.dtype == np.int32
    for i, g in enumerate(goals):
        assert np.array_equal(fields[i], plain_bfs(grid, g)), g
    assert (fields[-1] == UNREACHABLE).all()


def test_a_random_map_has_unreachable_pockets_that_stay_unreachable() -> None:
    grid = MAPS[1]
    labels = components(grid)
    goal = some_goals(grid, 1)[0]
    field = distance_fields(grid, [goal])[0]
    other = (labels != labels[goal]) & (labels > 0)
    assert other.any() and (field[other] == UNREACHABLE).all() and (field[grid.obstacles] == UNREACHABLE).all()


@pytest.mark.parametrize("levels", ["vectorised", "probed"])
def test_a_uint16_table_widens_when_a_distance_reaches_65535(levels: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(distances, "_deeper_than", lambda *_: levels == "vectorised")
    grid = serpentine(129, 512)  # the path is 129 * 512 + 128 = 66176 cells
    table = DistanceTable(grid, [(0, 0), (2, 0)], compact=True)
    d = table.rows([0, 1])
    assert table._store.dtype == np.int32
    free = ~grid.obstacles.reshape(-1)
    assert d[0][free].max() == 129 * 512 + 127 and d[1][free].max() == 129 * 512 + 127 - 1024
    assert (d[:, ~free] == UNREACHABLE).all()
    assert d[0][1 * 512 + 511] == 512 and d[0][2 * 512 + 511] == 513


def test_the_table_computes_fields_on_first_use_only() -> None:
    grid = MAPS[0]
    goals = some_goals(grid, 5)
    table = DistanceTable(grid, goals)
    assert table.computed == 0
    row = table.rows([3], cells=[0, 7, 8])
    assert table.computed == 1 and row.shape == (1, 3)
    assert np.array_equal(row[0], plain_bfs(grid, goals[3]).reshape(-1)[[0, 7, 8]])
    starts = np.array(some_goals(grid, 5, seed=9))
    d = table.of(starts)
    assert table.computed == 5
    assert d.tolist() == [int(plain_bfs(grid, g)[tuple(s)]) for g, s in zip(goals, starts)]


@pytest.mark.parametrize("compact", [False, True])
def test_flat_and_fields_are_read_only_int32_with_unreachable(compact: bool) -> None:
    grid = MAPS[1]
    goals = some_goals(grid, 3)
    table = DistanceTable(grid, goals, compact=compact)
    flat = table._flat
    assert flat.dtype == np.int32 and flat.shape == (3, grid.height * grid.width) and not flat.flags.writeable
    assert np.array_equal(flat, table.rows([0, 1, 2])) and (flat == UNREACHABLE).any()
    whole = table.rows()
    assert np.array_equal(whole, flat) and not whole.flags.writeable
    assert np.shares_memory(whole, table._store) != compact  # an int32 table hands out its own store
    assert np.array_equal(table.fields[2], plain_bfs(grid, goals[2]))


def test_after_actions_reads_the_neighbour_cells() -> None:
    grid = MAPS[0]
    starts, goals = agents_in_one_region(grid, 4)
    env = Env(make_instance(grid, starts, goals, max_steps=50))
    after = env.distances.after_actions(env.positions, env.neighbours)
    for a in range(4):
        ref = plain_bfs(grid, goals[a]).reshape(-1)
        nxt = np.where(env.neighbours[env.flat_positions[a]] < 0, env.flat_positions[a], env.neighbours[env.flat_positions[a]])
        assert after[a].tolist() == ref[nxt].tolist()


def test_lower_bound_and_the_environment_share_one_table() -> None:
    grid = MAPS[0]
    starts, goals = agents_in_one_region(grid, 6, seed=3)
    inst = make_instance(grid, starts, goals, max_steps=80)
    assert distance_cache_info().tables == 0  # validation labels components, it computes no field
    bound = lower_bound(inst)
    assert bound == max(int(plain_bfs(grid, g)[s]) for g, s in zip(goals, starts))
    table = distance_table(grid, inst.goals)
    assert table.computed == 6 and Env(inst).distances is table


def test_the_cache_is_bounded_in_bytes_and_keeps_the_newest_table() -> None:
    grid = MAPS[2]  # 441 cells: a 2-goal int32 table holds 3528 bytes
    set_distance_cache_mb(8000 / 2**20)
    tables = [distance_table(grid, some_goals(grid, 2, seed=s)) for s in range(4)]
    for t in tables:
        t.ensure()
    info = distance_cache_info()
    assert info.tables == 2 and info.bytes == 2 * tables[0].nbytes <= info.budget_bytes == 8000
    assert distance_table(grid, tables[3].goals) is tables[3]
    assert distance_table(grid, tables[0].goals) is not tables[0]  # evicted: a new, empty table
    big = distance_table(grid, some_goals(grid, 40))
    assert big.nbytes > 8000 and distance_cache_info().tables == 1  # larger than the budget: kept alone
    set_distance_cache_mb(0)
    assert distance_cache_info().tables == 0 and distance_table(grid, big.goals) is not big


def test_the_budget_comes_from_the_environment_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    assert distance_cache_budget() == 256 << 20
    monkeypatch.setenv("LLMDR_DISTANCE_CACHE_MB", "1.5")
    assert distance_cache_budget() == 3 << 19
    set_distance_cache_mb(2)
    assert distance_cache_budget() == 2 << 20  # the function wins over the variable
    set_distance_cache_mb(None)
    monkeypatch.setenv("LLMDR_DISTANCE_CACHE_MB", "lots")
    with pytest.raises(ValueError, match="LLMDR_DISTANCE_CACHE_MB must be a number of megabytes, got 'lots'"):
        distance_cache_budget()
    with pytest.raises(ValueError, match=">= 0 megabytes, got -1"):
        set_distance_cache_mb(-1)


@pytest.mark.parametrize("grid", MAPS, ids=lambda g: g.name)
def test_components_partition_the_free_cells_like_label_propagation(grid: Grid) -> None:
    ours, theirs = components(grid), connected_components(grid)
    assert ((ours == 0) == grid.obstacles).all() and ((theirs < 0) == grid.obstacles).all()
    free = ~grid.obstacles
    pairs = set(zip(ours[free].tolist(), theirs[free].tolist()))
    assert len(pairs) == len(set(ours[free].tolist())) == len(set(theirs[free].tolist()))


def test_neighbour_table_matches_the_action_deltas() -> None:
    grid = Grid(np.array([[0, 1, 0], [0, 0, 0]], dtype=bool))
    table = distances.neighbour_table(grid)
    assert table.dtype == np.int64
    # cells 0..5 row-major; columns: stay, up, down, left, right
    assert table.tolist() == [[0, -1, 3, -1, -1], [-1] * 5, [2, -1, 5, -1, -1],
                              [3, 0, -1, -1, 4], [4, -1, -1, 3, 5], [5, 2, -1, 4, -1]]


def test_the_compiled_bfs_writes_the_same_fields_as_csgraph(monkeypatch) -> None:
    """``llmdr._lacam.bfs`` against the csgraph path, int32 and uint16 tables, open maps and mazes."""
    from llmdr import native
    from llmdr.distances import DistanceTable
    from llmdr.generators import maze_map, random_map

    if native.MODULE is None:
        pytest.skip("llmdr._lacam is not built (no C compiler at install time)")
    for grid in (random_map(40, 40, 0.35, seed=4), maze_map(21, 21, seed=1)):
        free = np.flatnonzero(~grid.obstacles.reshape(-1))
        goals = np.stack(np.divmod(free[:: max(1, len(free) // 12)], grid.width), axis=1)
        tables = {}
        for impl in ("compiled", "python"):
            monkeypatch.setenv("LLMDR_BFS", impl)
            for compact in (False, True):
                tables[impl, compact] = DistanceTable(grid, goals, compact=compact).rows()
        reference = tables["python", False]
        assert all(np.array_equal(t, reference) for t in tables.values()), grid.name
