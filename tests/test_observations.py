"""Observation windows against hand-computed values on a tiny map."""

from __future__ import annotations

import time

import numpy as np
import pytest

from llmdr import Env, random_instance, random_map, warehouse_map
from llmdr.distances import UNREACHABLE, distance_fields
from llmdr.grid import Grid
from llmdr.observations import CHANNELS, DHC_CHANNELS, ObservationBuilder, ObservationSpec, heuristic_maps


def observe_once(grid, positions, goals, spec=None, priorities=None):
    """One-off observation: a fresh builder, reset on the map and goals."""
    builder = ObservationBuilder(spec)
    builder.reset(grid, goals)
    return builder.observe(positions, priorities)

# row 0: . . . .      agent 0 at (0, 0), goal (2, 2)
# row 1: . @ . .      agent 1 at (0, 1), on its goal
# row 2: . . . .      agent 2 at (2, 3), goal (0, 0)
GRID = Grid.from_rows(["....", ".@..", "...."])
POSITIONS = np.array([[0, 0], [0, 1], [2, 3]])
GOALS = np.array([[2, 2], [0, 1], [0, 0]])
PRIORITIES = np.array([2.0, 0.5, 3.0])
SPEC = ObservationSpec(radius=1, channels=CHANNELS)


def window(obs: np.ndarray, agent: int, channel: str) -> np.ndarray:
    return obs[agent, CHANNELS.index(channel)]


@pytest.fixture(scope="module")
def obs() -> np.ndarray:
    return observe_once(GRID, POSITIONS, GOALS, SPEC, PRIORITIES)


def test_shape_and_dtype(obs: np.ndarray) -> None:
    assert obs.shape == (3, len(CHANNELS), 3, 3)
    assert obs.dtype == np.float32


def test_agent_at_the_map_corner(obs: np.ndarray) -> None:
    expected = {
        "agents": [[0, 0, 0], [0, 0, 1], [0, 0, 0]],
        "obstacles": [[1, 1, 1], [1, 0, 0], [1, 0, 1]],
        "heuristic_up": [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
        "heuristic_down": [[0, 0, 0], [0, 1, 0], [0, 1, 0]],
        "heuristic_left": [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
        "heuristic_right": [[0, 0, 0], [0, 1, 1], [0, 0, 0]],
        "distance": [[1, 1, 1], [1, 0, -0.5], [1, -0.5, 1]],
        "at_goal": [[0, 0, 0], [0, 0, 1], [0, 0, 0]],
        "priority": [[0, 0, 0], [0, 0, -1], [0, 0, 0]],
    }
    for channel, want in expected.items():
        np.testing.assert_array_equal(window(obs, 0, channel), np.array(want, dtype=np.float32), err_msg=channel)


def test_agent_on_its_goal(obs: np.ndarray) -> None:
    expected = {
        "agents": [[0, 0, 0], [1, 0, 0], [0, 0, 0]],
        "heuristic_up": [[0, 0, 0], [0, 0, 0], [1, 0, 1]],
        "heuristic_down": [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
        "heuristic_left": [[0, 0, 0], [0, 0, 1], [0, 0, 0]],
        "heuristic_right": [[0, 0, 0], [1, 0, 0], [0, 0, 0]],
        "distance": [[1, 1, 1], [0.5, 0, 0.5], [1, 1, 1]],
        "at_goal": [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
        "priority": [[0, 0, 0], [1, 0, 0], [0, 0, 0]],
    }
    for channel, want in expected.items():
        np.testing.assert_array_equal(window(obs, 1, channel), np.array(want, dtype=np.float32), err_msg=channel)
    assert window(obs, 1, "distance")[1, 1] == 0.0


def test_outside_cells_obstacle_or_free() -> None:
    blocked = observe_once(GRID, POSITIONS, GOALS, ObservationSpec(1, ("obstacles",)))
    free = observe_once(GRID, POSITIONS, GOALS, ObservationSpec(1, ("obstacles",), outside_is_obstacle=False))
    np.testing.assert_array_equal(blocked[2, 0], [[0, 0, 1], [0, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(free[2, 0], np.zeros((3, 3)))
    np.testing.assert_array_equal(free[0, 0], [[0, 0, 0], [0, 0, 0], [0, 0, 1]])


def _reference_heuristic(grid: Grid, field: np.ndarray) -> np.ndarray:
    """DHC's loops, written out cell by cell."""
    h, w = grid.shape
    out = np.zeros((4, h, w), dtype=bool)
    for r in range(h):
        for c in range(w):
            if grid.obstacles[r, c]:
                continue
            out[0, r, c] = r > 0 and field[r - 1, c] < field[r, c]
            out[1, r, c] = r < h - 1 and field[r + 1, c] < field[r, c]
            out[2, r, c] = c > 0 and field[r, c - 1] < field[r, c]
            out[3, r, c] = c < w - 1 and field[r, c + 1] < field[r, c]
    return out


def test_heuristic_matches_the_cell_by_cell_definition() -> None:
    grid = random_map(9, 11, 0.3, seed=4)
    free = [tuple(c) for c in np.argwhere(~grid.obstacles)[:5].tolist()]
    fields = distance_fields(grid, free)
    got = heuristic_maps(fields, grid.obstacles)
    for i in range(len(free)):
        np.testing.assert_array_equal(got[i], _reference_heuristic(grid, fields[i]))


@pytest.mark.parametrize("radius", [2, 3, 5])
def test_any_radius_matches_a_direct_crop(radius: int) -> None:
    inst = random_instance(random_map(16, 13, 0.2, seed=radius), 12, seed=radius)
    spec = ObservationSpec(radius, DHC_CHANNELS)
    obs = observe_once(inst.grid, inst.starts, inst.goals, spec)
    assert obs.shape == (12, 6, 2 * radius + 1, 2 * radius + 1)
    padded = np.pad(inst.grid.obstacles, radius, constant_values=True)
    occupied = np.zeros(inst.grid.shape, bool)
    occupied[inst.starts[:, 0], inst.starts[:, 1]] = True
    occupied = np.pad(occupied, radius)
    for i, (r, c) in enumerate(inst.starts.tolist()):
        np.testing.assert_array_equal(obs[i, 1], padded[r : r + 2 * radius + 1, c : c + 2 * radius + 1])
        crop = occupied[r : r + 2 * radius + 1, c : c + 2 * radius + 1].copy()
        crop[radius, radius] = False
        np.testing.assert_array_equal(obs[i, 0], crop)


def test_builder_follows_the_agents_between_steps() -> None:
    inst = random_instance(random_map(12, 12, 0.1, seed=1), 6, seed=1)
    env = Env(inst)
    builder = ObservationBuilder(ObservationSpec(4, CHANNELS))
    builder.reset(inst.grid, inst.goals, env.distances.fields)
    for _ in range(5):
        env.step(np.random.default_rng(env.step_count).integers(0, 5, size=6))
        prio = np.arange(6, dtype=float)
        got = builder.observe(env.positions, prio)
        np.testing.assert_array_equal(got, observe_once(inst.grid, env.positions, inst.goals, ObservationSpec(4, CHANNELS), prio))


def test_spec_validation_and_metadata_round_trip() -> None:
    with pytest.raises(ValueError, match="radius"):
        ObservationSpec(0)
    with pytest.raises(ValueError, match="unknown observation channels"):
        ObservationSpec(4, ("agents", "smell"))
    spec = ObservationSpec(3, ("obstacles", "distance"), outside_is_obstacle=False)
    assert ObservationSpec.from_metadata(spec.to_metadata()) == spec
    with pytest.raises(ValueError, match="priorities"):
        observe_once(GRID, POSITIONS, GOALS, ObservationSpec(1, ("priority",)))


def test_sixty_four_agents_on_the_warehouse_are_fast() -> None:
    inst = random_instance(warehouse_map(), 64, seed=3)
    builder = ObservationBuilder(ObservationSpec(4, CHANNELS))
    builder.reset(inst.grid, inst.goals)
    prio = np.arange(64, dtype=float)
    builder.observe(inst.starts, prio)
    t0 = time.perf_counter()
    for _ in range(50):
        builder.observe(inst.starts, prio)
    per_step = (time.perf_counter() - t0) / 50
    assert per_step < 0.005, f"{per_step * 1e3:.2f} ms per step"  # ~0.15 ms here; loose for a loaded CI machine


def _padded_static_reference(grid, fields, positions, radius):
    """Heuristic and distance windows cut from whole padded maps (how they were built before)."""
    heur = np.pad(heuristic_maps(fields, grid.obstacles), ((0, 0), (0, 0), (radius, radius), (radius, radius)))
    far = 30000
    d = np.pad(np.where(fields >= UNREACHABLE, far, np.minimum(fields, far - 1)), ((0, 0), (radius, radius), (radius, radius)),
               constant_values=far)
    out = []
    for i, (r, c) in enumerate(positions.tolist()):
        win = d[i, r : r + 2 * radius + 1, c : c + 2 * radius + 1].astype(np.float32)
        rel = np.clip((win - win[radius, radius]) / (2 * radius), -1.0, 1.0)
        out.append(np.concatenate([heur[i, :, r : r + 2 * radius + 1, c : c + 2 * radius + 1].astype(np.float32),
                                   np.where(win >= far, np.float32(1.0), rel)[None]]))
    return np.stack(out)


@pytest.mark.parametrize("grid_name", ["warehouse", "random"])
def test_static_channels_equal_the_padded_map_windows_along_seeded_episodes(grid_name: str) -> None:
    """Agents at the map edge, next to blocked and unreachable cells: every window bit-identical."""
    from llmdr.observations import STATIC_CHANNELS
    from llmdr.policies import GreedyPolicy, greedy_actions

    grid = warehouse_map() if grid_name == "warehouse" else random_map(20, 23, 0.35, seed=2)  # pockets: unreachable cells
    inst = random_instance(grid, 40, seed=11, max_steps=60)
    env = Env(inst)
    policy = GreedyPolicy(noise=0.4, seed=3)
    fields = env.distances.fields
    for radius in (1, 4):
        builder = ObservationBuilder(ObservationSpec(radius, STATIC_CHANNELS))
        builder.reset(inst.grid, inst.goals, fields)
        env.restore(type(env.snapshot())(inst.starts.copy(), 0))
        for _ in range(25):
            np.testing.assert_array_equal(builder.observe(env.positions),
                                          _padded_static_reference(inst.grid, fields, env.positions, radius))
            env.step(greedy_actions(policy.action_probs(env)))
