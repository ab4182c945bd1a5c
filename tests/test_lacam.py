"""LaCAM (``llmdr.lacam``): complete where PIBT is not, unsolvable and timeout told apart, refinement
never longer; ``--method lacam`` through the library, the CLI and the bench config."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import llmdr.lacam as lacam_module
from llmdr import (
    Env,
    Grid,
    LacamResult,
    RunConfig,
    lacam_solve,
    load_instance_set,
    make_instance,
    native,
    run_episode,
    validate_paths,
    validate_trajectory_file,
)
from llmdr.bench.config import BenchConfigError, load_bench_config, parse_method
from llmdr.cli import app
from llmdr.distances import DistanceTable, neighbour_table
from llmdr.registry import method_needs

CORRIDOR = Grid.from_rows([".....", "@@.@@"])  # a one-wide corridor with a side pocket under its middle


@pytest.fixture(autouse=True, params=["compiled", "python"])
def implementation(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test runs on both searches: the C extension and the pure-Python fallback."""
    if request.param == "compiled" and native.MODULE is None:
        pytest.skip("llmdr._lacam is not built (no C compiler at install time)")
    monkeypatch.setenv("LLMDR_LACAM", request.param)
    assert lacam_module.compiled() == (request.param == "compiled")
    return str(request.param)


def test_the_compiled_search_is_built_where_a_compiler_exists() -> None:
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler here: the pure-Python search is used")
    assert native.MODULE is not None, "setup.py did not build llmdr._lacam (pip install -e . rebuilds it)"


def solve_on(grid: Grid, starts: list[tuple[int, int]], goals: list[tuple[int, int]], **kwargs) -> tuple[Env, LacamResult]:
    env = Env(make_instance(grid, starts, goals, max_steps=64))
    return env, lacam_solve(env.neighbours, env.flat_positions, env.goal_flat, env.distances._flat, **kwargs)


def checked_paths(env: Env, result: LacamResult) -> np.ndarray:
    """The plan as ``(n, T + 1, 2)`` paths, after checking it with the library's validator."""
    assert result.status == "solved" and result.plan is not None
    paths = np.stack(np.divmod(result.plan.T, env.width), axis=-1)
    validate_paths(env.grid, env.instance.starts, env.instance.goals, paths, success=True, steps=len(result.plan) - 1)
    return paths


def test_two_agents_swap_through_a_corridor_with_a_side_pocket_where_pibt_fails() -> None:
    starts, goals = [(0, 0), (0, 4)], [(0, 4), (0, 0)]
    pibt = run_episode(make_instance(CORRIDOR, starts, goals, max_steps=64), RunConfig("pibt"))
    assert not pibt.result.success
    env, result = solve_on(CORRIDOR, starts, goals)
    paths = checked_paths(env, result)
    assert result.makespan == 6 and len(paths[0]) == 7  # one agent steps into the pocket: 4 + 2 steps
    assert (paths[:, :, 0] == 1).any()


def test_agents_that_must_swap_in_a_closed_pocket_are_unsolvable_whatever_the_rest_holds() -> None:
    grid = Grid.from_rows(["..@....", "@@@....", "@@@...."])
    starts, goals = [(0, 0), (0, 1), (0, 3), (2, 6)], [(0, 1), (0, 0), (2, 6), (0, 3)]
    _, result = solve_on(grid, starts, goals, time_limit=5.0)
    assert result.status == "unsolvable" and result.plan is None
    assert result.nodes < 10 and result.seconds < 1.0  # the pocket alone is searched, and exhausted at once


def test_unreachable_goal_is_unsolvable_without_search() -> None:
    grid = Grid.from_rows(["..@.."])  # (instances refuse this; the solver is asked directly)
    dist = DistanceTable(grid, [(0, 4)])._flat
    result = lacam_solve(neighbour_table(grid), np.array([0]), np.array([4]), dist)
    assert (result.status, result.nodes) == ("unsolvable", 0)


def test_budgets_that_run_out_report_a_timeout(data_dir: Path) -> None:
    inst = load_instance_set("paper100/random32_64agents", data=data_dir).instances[0]
    env = Env(inst)
    args = (env.neighbours, env.flat_positions, env.goal_flat, env.distances._flat)
    by_nodes = lacam_solve(*args, node_limit=5)
    assert (by_nodes.status, by_nodes.plan, by_nodes.nodes) == ("timeout", None, 5)
    assert lacam_solve(*args, time_limit=1e-9).status == "timeout"
    full = lacam_solve(*args, time_limit=10.0)
    checked_paths(env, full)
    assert full.makespan is not None and full.makespan >= int(env.distances.of(env.positions).max())


def test_refinement_never_makes_the_plan_longer(data_dir: Path) -> None:
    inst = load_instance_set("paper100/random32_64agents", data=data_dir).instances[1]
    env = Env(inst)
    args = (env.neighbours, env.flat_positions, env.goal_flat, env.distances._flat)
    first, refined = lacam_solve(*args), lacam_solve(*args, refine=0.5)
    checked_paths(env, first), checked_paths(env, refined)
    assert first.makespan is not None and refined.makespan is not None
    assert refined.makespan <= first.makespan and refined.refined == (refined.makespan < first.makespan)
    assert refined.makespan >= int(env.distances.of(env.positions).max())
    env2, corridor = solve_on(CORRIDOR, [(0, 0), (0, 4)], [(0, 4), (0, 0)], refine=0.2)
    assert corridor.makespan == 6 and not corridor.refined  # already optimal
    checked_paths(env2, corridor)


def test_blocked_cells_are_never_entered() -> None:
    grid = Grid.from_rows(["...", "...", "..."])
    blocked = np.zeros(9, dtype=bool)
    blocked[4] = True  # the centre held by an agent outside the problem
    env, result = solve_on(grid, [(0, 0)], [(2, 2)], blocked=blocked)
    paths = checked_paths(env, result)
    assert result.makespan == 4 and not (paths[0] == [1, 1]).all(axis=1).any()
    closed = np.ones(9, dtype=bool)
    closed[[0, 1, 2]] = False
    assert solve_on(grid, [(0, 0), (0, 2)], [(0, 2), (0, 0)], blocked=closed)[1].status == "unsolvable"


def test_a_problem_with_blocked_cells_is_the_search_on_the_open_cells_alone() -> None:
    """With ``blocked``, the search runs on the open cells renumbered in their order: the same plans (and node
    counts) as on the whole map with the moves into blocked cells taken away. The node budget decides (a time
    limit that a loaded machine reached first would make the counts differ)."""
    from llmdr import random_instance
    from llmdr.generators import random_map

    rng = np.random.default_rng(7)
    for seed in range(5):
        grid = random_map(14, 14, 0.2, seed=seed)
        inst = random_instance(grid, 6, seed=seed)
        table = neighbour_table(grid)
        starts = inst.starts[:, 0] * grid.width + inst.starts[:, 1]
        goals = inst.goals[:, 0] * grid.width + inst.goals[:, 1]
        blocked = rng.random(len(table)) < 0.15
        blocked[starts] = blocked[goals] = False
        masked = table.copy()
        moves = masked[:, 1:]
        moves[(moves >= 0) & blocked[np.maximum(moves, 0)]] = -1
        dist = DistanceTable(grid, inst.goals).rows().astype(np.int64)
        a = lacam_solve(table, starts, goals, dist, node_limit=2000, seed=seed, blocked=blocked, time_limit=60.0)
        b = lacam_solve(masked, starts, goals, dist, node_limit=2000, seed=seed, time_limit=60.0)
        assert a.status == b.status and a.nodes == b.nodes
        assert (a.plan is None) == (b.plan is None) and (a.plan is None or np.array_equal(a.plan, b.plan))


def test_lacam_method_records_its_outcome_and_waits_without_a_plan() -> None:
    grid = Grid.from_rows(["..@.."])
    solvable = run_episode(make_instance(grid, [(0, 0)], [(0, 1)], max_steps=9), RunConfig("lacam:time=2"))
    assert solvable.result.success and solvable.result.steps == 1
    assert solvable.result.extra["lacam"]["status"] == "solved"
    assert solvable.result.extra["decisions"]["solver"] == 1
    stuck = run_episode(make_instance(grid, [(0, 0), (0, 1)], [(0, 1), (0, 0)], max_steps=9), RunConfig("lacam"))
    assert not stuck.result.success and stuck.result.steps == 9
    assert stuck.result.extra["lacam"]["status"] == "unsolvable"
    assert stuck.trajectory.config["method"] == "lacam"
    assert method_needs("lacam:time=2") == method_needs("lacam") and not method_needs("lacam").policy


@pytest.mark.parametrize("spec", ["lacam:speed=2", "lacam:time=0", "lacam:time=fast", "pibt:time=1", "lacam:time"])
def test_bad_method_options_are_refused_with_the_spec(spec: str) -> None:
    with pytest.raises(ValueError, match="method"):
        RunConfig(spec)


def test_cli_run_method_lacam_writes_a_valid_trajectory(tmp_path: Path) -> None:
    out = tmp_path / "lacam.json"
    res = CliRunner().invoke(app, ["run", "--method", "lacam:time=2", "--agents", "8", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "lacam(time=2)" in res.output
    doc = validate_trajectory_file(out)
    assert doc == json.loads(out.read_text())
    assert doc["config"]["method"] == "lacam:time=2" and doc["success"] and doc["result"]["extra"]["lacam"]["status"] == "solved"
    check = CliRunner().invoke(app, ["validate", str(out)])
    assert check.exit_code == 0, check.output


def test_bench_parses_lacam_columns_and_tables_have_one() -> None:
    assert (parse_method("lacam").label, parse_method("lacam").method) == ("lacam", "lacam")
    timed = parse_method("lacam:time=2")
    assert (timed.label, timed.method) == ("lacam(time=2)", "lacam:time=2")
    assert parse_method("lacam(time=2, refine=1)").method == "lacam:time=2,refine=1"
    for bad in ("lacam(speed=1)", "lacam+llmdr"):
        with pytest.raises(BenchConfigError):
            parse_method(bad)
    for table in ("table1", "table2"):
        assert "lacam" in [m.label for m in load_bench_config(table).methods]


def test_rotation_agents_are_the_agents_round_a_cycle_of_cells() -> None:
    # 0 -> 1 -> 5 -> 4 -> 0 on a 4-wide map: a rotation round a 2x2 block; agent 4 moves on a chain of its own
    current, nxt = np.array([0, 1, 5, 4, 10]), np.array([1, 5, 4, 0, 11])
    assert lacam_module.rotation_agents(current, nxt).tolist() == [0, 1, 2, 3]
    assert lacam_module.rotation_agents(np.array([0, 1, 5]), np.array([1, 5, 6])).size == 0  # a chain to a free cell
    assert lacam_module.rotation_agents(np.array([0, 1]), np.array([0, 1])).size == 0


def test_without_rotations_no_step_of_the_plan_is_one_and_dense_instances_still_solve() -> None:
    """POGEMA's priority rule cannot run a rotation: ``rotations=False`` plans none (PIBT's agents on a cycle stay),
    on dense open maps where the plain search's plans have rotations, and every plan still solves its instance."""
    from llmdr import random_instance, random_map

    grid = random_map(20, 20, 0.1, seed=4)
    with_rotations = 0
    for seed in range(4):
        inst = random_instance(grid, 96, seed=seed)
        env = Env(inst)
        rows = env.distances.rows()
        for rotations in (True, False):
            found = lacam_solve(env.neighbours, env.flat_positions, env.goal_flat, rows, time_limit=30.0,
                                node_limit=200_000, seed=seed, rotations=rotations)
            assert found.status == "solved" and found.plan is not None
            plan = found.plan
            validate_paths(inst.grid, inst.starts, inst.goals, np.stack(np.divmod(plan.T, env.width), axis=2).tolist(),
                           True, len(plan) - 1)
            turns = sum(lacam_module.rotation_agents(plan[t], plan[t + 1]).size > 0 for t in range(len(plan) - 1))
            if rotations:
                with_rotations += turns
            else:
                assert turns == 0
    assert with_rotations > 0  # the instances are ones where rotations come up
