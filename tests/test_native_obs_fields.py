"""The compiled observation windows and lead cost field equal their NumPy / scipy twins bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from llmdr import Env, native, random_instance, random_map, warehouse_map
from llmdr.observations import (
    CHANNELS,
    DHC_CHANNELS,
    DYNAMIC_CHANNELS,
    STATIC_CHANNELS,
    ObservationBuilder,
    ObservationSpec,
)
from llmdr.strategies import CellGraph

pytestmark = pytest.mark.skipif(native.MODULE is None, reason="llmdr._lacam is not built (no C compiler at install time)")

SHIPPED = ("agents", "obstacles", "heuristic_up", "heuristic_down", "heuristic_left", "heuristic_right",
           "distance", "at_goal", "priority")
CHANNEL_LISTS = (STATIC_CHANNELS, DYNAMIC_CHANNELS, DHC_CHANNELS, SHIPPED, CHANNELS[::-1], ("priority",), ("distance",))


def compiled_and_twin(monkeypatch, switch, compute):
    """``compute()`` compiled, then with the switch ``switch`` set to ``python`` (the NumPy / scipy twin)."""
    compiled = compute()
    with monkeypatch.context() as m:
        m.setenv(switch, "python")
        twin = compute()
    return compiled, twin


def both_observations(monkeypatch, builder, positions, priorities, visible):
    """``builder.observe`` compiled, then with ``LLMDR_OBS=python``."""
    return compiled_and_twin(monkeypatch, "LLMDR_OBS", lambda: builder.observe(positions, priorities, visible))


def assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))  # -0.0 and 0.0 differ here


def random_steps(grid, agents: int, seed: int, steps: int):
    """Positions after each of ``steps`` random joint actions (the first: the starts), with the goals."""
    env = Env(random_instance(grid, agents, seed=seed, max_steps=steps + 1))
    rng = np.random.default_rng(seed)
    out = [env.positions.copy()]
    for _ in range(steps - 1):
        env.step(rng.integers(0, 5, size=agents))
        out.append(env.positions.copy())
    return env.goals, out


@pytest.mark.parametrize("outside", [True, False])
@pytest.mark.parametrize("channels", CHANNEL_LISTS, ids=lambda c: ",".join(c))
def test_observations_equal_the_numpy_path_on_random_maps_and_steps(monkeypatch, channels, outside):
    """Every channel list, radius 4 (and 2), obstacles outside the map both ways, priorities with ties,
    POGEMA-style visibility masks: the compiled windows carry the NumPy path's exact bits."""
    rng = np.random.default_rng(len(channels) + outside)
    for seed, (h, w, density, agents) in enumerate([(12, 17, 0.2, 30), (25, 9, 0.35, 40), (6, 6, 0.1, 12)]):
        grid = random_map(h, w, density, seed=seed)
        goals, steps = random_steps(grid, agents, seed, 4)
        for radius in (4, 2):
            builder = ObservationBuilder(ObservationSpec(radius, channels, outside))
            builder.reset(grid, goals)
            for pos in steps:
                prio = rng.integers(-2, 3, size=agents).astype(np.float64)  # ties, zeros and negatives
                visible = None if rng.random() < 0.3 else rng.random(agents) < 0.7
                assert_same_bits(*both_observations(monkeypatch, builder, pos, prio, visible))


@pytest.mark.parametrize("channels", CHANNEL_LISTS, ids=lambda c: ",".join(c))
def test_heuristic_and_distance_windows_read_off_the_fields_equal_the_numpy_path(monkeypatch, channels):
    """The heuristic bits and clipped distances the compiled path reads off the fields, radius 4 and 1, agents
    on every cell (map edges included): real BFS fields on maps with unreachable pockets, as int32 arrays
    and as uint16 and int32 distance tables, and synthetic fields past the cap (30,000) and unreachable."""
    from llmdr.distances import UNREACHABLE, DistanceTable, distance_fields

    rng = np.random.default_rng(len(channels))
    for seed, (h, w, density, agents) in enumerate([(12, 17, 0.35, 9), (1, 9, 0.0, 2), (7, 1, 0.0, 3), (20, 20, 0.2, 16)]):
        grid = random_map(h, w, density, seed=seed)
        goals = random_instance(grid, agents, seed=seed).goals
        real = distance_fields(grid, [tuple(g) for g in goals.tolist()])
        synthetic = rng.integers(0, 40_000, size=real.shape).astype(np.int32)
        synthetic[rng.random(real.shape) < 0.2] = UNREACHABLE
        cells = np.array([(r, c) for r in range(h) for c in range(w)])
        for fields in (real, synthetic, DistanceTable(grid, goals, compact=True), DistanceTable(grid, goals, compact=False)):
            for radius in (4, 1):
                builder = ObservationBuilder(ObservationSpec(radius, channels))
                builder.reset(grid, goals, fields)
                for k in range(0, len(cells), agents):
                    pos = cells[np.arange(k, k + agents) % len(cells)]
                    assert_same_bits(*both_observations(monkeypatch, builder, pos, np.zeros(agents), None))


def test_a_uint16_table_gives_the_windows_of_an_int32_one(monkeypatch):
    from llmdr.distances import DistanceTable

    grid = warehouse_map()
    env = Env(random_instance(grid, 30, seed=5))
    out = []
    for compact in (True, False):
        builder = ObservationBuilder(ObservationSpec(4, CHANNELS))
        builder.reset(grid, env.goals, DistanceTable(grid, env.goals, compact=compact))
        out.append(builder.observe(env.positions, np.linspace(0, 1, 30)))
    assert_same_bits(*out)
    with pytest.raises(ValueError, match="fields of shape"):
        ObservationBuilder(ObservationSpec(4, CHANNELS)).reset(grid, env.goals, np.zeros((3, 2, 2), np.int32))


def test_an_active_agent_may_share_a_cell_with_one_that_left(monkeypatch):
    """Agents that left (not visible) are not drawn, even on the cell of an active agent; visible agents
    stacked on one cell read as the last of them, in both paths; the own cell is always cleared."""
    grid = warehouse_map()
    env = Env(random_instance(grid, 20, seed=3))
    builder = ObservationBuilder(ObservationSpec(4, CHANNELS, True))
    builder.reset(grid, env.goals)
    pos = env.positions.copy()
    pos[1] = pos[0]  # agent 1 left the map on agent 0's cell
    pos[3] = pos[2] = env.goals[2]  # two visible agents stacked on agent 2's goal
    visible = np.ones(20, dtype=bool)
    visible[[1, 6]] = False
    prio = np.linspace(1.0, -1.0, 20)
    compiled, twin = both_observations(monkeypatch, builder, pos, prio, visible)
    assert_same_bits(compiled, twin)
    assert compiled[0, 0, 4, 4] == 0.0 and compiled[1, 0, 4, 4] == 0.0


def test_bad_positions_and_missing_priorities_fail_loudly_in_both_paths(monkeypatch):
    grid = random_map(8, 8, 0.1, seed=0)
    goals, steps = random_steps(grid, 5, 0, 1)
    builder = ObservationBuilder(ObservationSpec(4, CHANNELS))
    builder.reset(grid, goals)
    outside = steps[0].copy()
    outside[2] = [8, 0]
    for switch in ("", "python"):
        monkeypatch.setenv("LLMDR_OBS", switch)
        with pytest.raises(ValueError, match="priorit"):
            builder.observe(steps[0])
        with pytest.raises(ValueError, match="map"):
            builder.observe(outside, np.zeros(5))
        with pytest.raises(ValueError, match="map"):
            builder.observe(-outside, np.zeros(5))


def both_fields(monkeypatch, graph, goal, cost, limit):
    """``graph.distances`` compiled, then with ``LLMDR_LEAD=python`` (scipy's dijkstra)."""
    return compiled_and_twin(monkeypatch, "LLMDR_LEAD", lambda: graph.distances(goal, cost, limit))


@pytest.mark.parametrize("density", [0.0, 0.2, 0.35])
def test_lead_fields_equal_scipys_dijkstra(monkeypatch, density):
    """Random maps, unit costs with surcharges on random cells or arbitrary costs, limits from 0 to inf:
    the same float64 values (inf beyond the limit), not merely close."""
    rng = np.random.default_rng(int(100 * density))
    grid = random_map(30, 40, density, seed=int(10 * density))
    env = Env(random_instance(grid, 8, seed=1))
    graph = CellGraph.of(env)
    free = np.flatnonzero(~grid.obstacles.reshape(-1))
    for trial in range(12):
        goal = int(rng.choice(free))
        extra = np.zeros(env.num_cells)
        extra[rng.choice(free, size=len(free) // 5, replace=False)] = [10.0, 0.37, 2.5, 1e-3][trial % 4]
        cost = 1.0 + extra if trial < 8 else rng.uniform(1.0, 3.0, size=env.num_cells)
        for limit in (0.0, 3.0, 17.3, 60.0, float(rng.uniform(5, 90)), np.inf):
            compiled, twin = both_fields(monkeypatch, graph, goal, cost, limit)
            assert compiled.dtype == twin.dtype == np.float64
            assert np.array_equal(compiled.view(np.uint64), twin.view(np.uint64))
    assert np.isinf(compiled).sum() == np.isinf(twin).sum() >= grid.obstacles.sum()


@pytest.mark.parametrize("density", [0.0, 0.2, 0.35])
def test_lead_fields_toward_an_anchor_equal_the_twins_and_the_full_field_where_settled(monkeypatch, density):
    """The A* toward an anchor, with whole-number surcharges (the resolver's): compiled and twin bit for bit,
    each finite value the full field's, finite exactly on the cells within the slack of the anchor's value.
    Fractional costs: the same values up to rounding (paths of equal cost may sum in another order)."""
    rng = np.random.default_rng(7 + int(100 * density))
    grid = random_map(30, 40, density, seed=3 + int(10 * density))
    env = Env(random_instance(grid, 8, seed=2))
    graph = CellGraph.of(env)
    free = np.flatnonzero(~grid.obstacles.reshape(-1))
    row, col = np.divmod(np.arange(env.num_cells), env.width)
    for trial in range(12):
        goal, anchor = (int(c) for c in rng.choice(free, size=2, replace=False))
        extra = np.zeros(env.num_cells)
        extra[rng.choice(free, size=len(free) // 5, replace=False)] = [10.0, 1.0, 3.0][trial % 3]
        cost = 1.0 + extra if trial < 9 else rng.uniform(1.0, 3.0, size=env.num_cells)
        full = graph.distances(goal, cost, np.inf)
        for slack in (0.0, 2.0, 22.0):
            compiled, twin = compiled_and_twin(
                monkeypatch, "LLMDR_LEAD", lambda g=goal, c=cost, t=(anchor, slack): graph.distances(g, c, np.inf, toward=t))
            if trial >= 9:
                both = np.isfinite(compiled) & np.isfinite(twin)
                assert np.allclose(compiled[both], twin[both], rtol=1e-12) and both.sum() > 0.9 * np.isfinite(twin).sum()
                continue
            assert np.array_equal(compiled.view(np.uint64), twin.view(np.uint64))
            settled = np.isfinite(compiled)
            assert np.array_equal(compiled[settled], full[settled])
            keys = full + cost.min() * (np.abs(row - anchor // env.width) + np.abs(col - anchor % env.width))
            assert np.array_equal(settled, (keys <= full[anchor] + slack) & np.isfinite(full))
            if np.isfinite(full[anchor]):
                assert settled[anchor] and settled.sum() <= np.isfinite(full).sum()


def test_lead_field_rejects_bad_costs_and_goals():
    env = Env(random_instance(random_map(6, 6, 0.0, seed=0), 2, seed=0))
    graph = CellGraph.of(env)
    with pytest.raises(ValueError, match="anchor"):
        graph.distances(0, np.ones(env.num_cells), np.inf, toward=(env.num_cells, 1.0))
    cost = np.ones(env.num_cells)
    cost[3] = -1.0
    with pytest.raises(ValueError, match="negative"):
        graph.distances(0, cost, np.inf)
    with pytest.raises(ValueError, match="goal"):
        graph.distances(env.num_cells, np.ones(env.num_cells), np.inf)


def test_sampling_draws_equal_numpys_generator_bit_for_bit(monkeypatch):
    """The compiled SeedSequence + PCG64 draw against ``default_rng((seed, step)).uniform``, seeds and steps
    over the 32-bit range, shapes from one value to a large fleet; out of range falls back to NumPy."""
    from llmdr.learned.local_policy import seeded_uniform

    for seed in (0, 1, 7, 65535, 123456789, 2**32 - 1):
        for step in (0, 1, 2, 31, 512, 99991, 2**31, 2**32 - 1):
            for shape in ((1, 5), (64, 5), (1024, 5)):
                compiled, twin = compiled_and_twin(
                    monkeypatch, "LLMDR_NOISE", lambda a=seed, t=step, s=shape: seeded_uniform(a, t, s))
                expect = np.random.default_rng((seed, step)).uniform(1e-12, 1.0, shape)
                assert compiled.view(np.uint64).tolist() == twin.view(np.uint64).tolist() == expect.view(np.uint64).tolist()
    assert np.array_equal(seeded_uniform(2**32, 3, (2, 5)), np.random.default_rng((2**32, 3)).uniform(1e-12, 1.0, (2, 5)))



def test_a_switch_set_or_cleared_at_run_time_takes_effect_at_once(monkeypatch):
    from llmdr.native import MODULE, native

    if MODULE is None:
        pytest.skip("the compiled module is not built")
    assert native("LLMDR_TEST_SWITCH") is MODULE
    monkeypatch.setenv("LLMDR_TEST_SWITCH", "Python")
    assert native("LLMDR_TEST_SWITCH") is None
    monkeypatch.setenv("LLMDR_TEST_SWITCH", "compiled")
    assert native("LLMDR_TEST_SWITCH") is MODULE
    monkeypatch.delenv("LLMDR_TEST_SWITCH")
    assert native("LLMDR_TEST_SWITCH") is MODULE
