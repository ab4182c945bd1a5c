"""POGEMA integration: semantics and validator (always), conversions, observations, policies and
benchmark instances against a real POGEMA (skipped when pogema is not installed: the main venv;
CI runs this file again in a venv with ``.[pogema]``)."""

import importlib.util

import numpy as np
import pytest

from llmdr import Grid, RunConfig, make_instance, random_instance, run_episode
from llmdr.env import PogemaEnv, make_env, priority_step
from llmdr.errors import IllegalMoveError
from llmdr.types import Action as A
from llmdr.validator import validate_paths, validate_trajectory

HAS_POGEMA = importlib.util.find_spec("pogema") is not None and importlib.util.find_spec("pogema_toolbox") is not None
needs_pogema = pytest.mark.skipif(not HAS_POGEMA, reason="pogema is not installed: pip install 'llmdr[pogema]' "
                                                         "(CI runs these in their own venv)")


def pogema_env_for(rows, starts, goals):
    return make_env(make_instance(Grid.from_rows(rows), starts, goals), "pogema")


# -- semantics (no pogema needed) ------------------------------------------------------------
def test_priority_lower_index_follows_higher_does_not():
    # agent 0 wants the cell agent 1 leaves: blocked (1 still holds it at 0's turn)
    assert priority_step(np.array([0, 1]), np.array([1, 2]), np.array([True, True])).tolist() == [0, 2]
    # agent 1 follows agent 0 (0 moved first): both move
    assert priority_step(np.array([1, 0]), np.array([2, 1]), np.array([True, True])).tolist() == [2, 1]


def test_priority_swap_and_vertex_conflict():
    assert priority_step(np.array([0, 1]), np.array([1, 0]), np.array([True, True])).tolist() == [0, 1]
    # three agents want cell 1: the lowest index takes it
    assert priority_step(np.array([2, 0, 4]), np.array([1, 1, 1]), np.ones(3, bool)).tolist() == [1, 0, 4]


def sequential_priority_step(current, proposed, active):
    """The rule as POGEMA states it: active agents move one at a time, in index order, into a wanted cell no
    active agent stands on at that moment."""
    now = current.copy()
    for i in np.flatnonzero(active):
        if proposed[i] != now[i] and not (active & (now == proposed[i])).any():
            now[i] = proposed[i]
    return now


def test_priority_step_equals_moving_agents_one_by_one():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        cells = int(rng.integers(2, 40))
        n = int(rng.integers(1, min(cells, 16) + 1))
        current = rng.permutation(cells)[:n]
        active = rng.random(n) < 0.8
        current[~active] = rng.integers(0, cells, int((~active).sum()))  # arrived agents may share a cell
        proposed = np.where(rng.random(n) < 0.3, current, rng.integers(0, cells, n))
        want = sequential_priority_step(current, proposed, active)
        assert priority_step(current, proposed, active).tolist() == want.tolist(), (current, proposed, active)


def test_arrived_agent_leaves_the_map():
    env = pogema_env_for(["...."], [[0, 1], [0, 0]], [[0, 2], [0, 3]])
    env.step(np.array([A.RIGHT, A.RIGHT]))  # 0 arrives at (0, 2); 1 follows into (0, 1)
    assert env.active.tolist() == [False, True]
    env.step(np.array([A.STAY, A.RIGHT]))  # 1 enters the arrived agent's cell
    assert env.positions.tolist() == [[0, 2], [0, 2]]
    env.move_to(np.array([3, 3]))  # the arrived agent's move is ignored
    assert env.positions.tolist() == [[0, 2], [0, 3]] and env.done()


def test_an_agent_that_left_the_map_blocks_no_resolver_and_no_observation():
    from llmdr import make_policy
    from llmdr.strategies import StrategizedPibt, on_map_step

    # agent 0 arrives at (0, 1) and leaves; agent 1 must pass through that cell to reach (0, 3)
    env = pogema_env_for(["...."], [[0, 0], [0, 1]], [[0, 1], [0, 3]])
    env.step(np.array([A.STAY, A.STAY]))
    env.restore(type(env.snapshot())(np.array([[0, 1], [0, 0]]), 1))  # 0 on its goal (gone), 1 behind it
    assert env.active.tolist() == [False, True]
    prio = np.array([0.0, 1.0])
    order = np.tile(np.array([A.RIGHT, A.STAY, A.LEFT, A.UP, A.DOWN]), (2, 1))
    assert on_map_step(env, prio, order, {}).tolist() == [1, 1]  # 1 enters the cell of the agent that left
    resolver = StrategizedPibt()
    resolver.start(env, [])
    probs = np.full((2, 5), 0.05)
    probs[:, A.RIGHT] = 0.8
    assert resolver.step(env, probs).tolist() == [1, 1]
    policy = make_policy("learned")
    policy.reset(env.instance)
    agents = policy.builder.spec.channels.index("agents")
    r = policy.builder.spec.radius
    assert policy.observe(env)[1, agents, r, r + 1] == 0.0  # agent 1 does not see the agent that left
    dhc = make_env(env.instance)
    dhc.restore(env.snapshot())
    assert policy.observe(dhc)[1, agents, r, r + 1] == 1.0  # under DHC rules it is still there


def test_dhc_default_unchanged():
    env = make_env(make_instance(Grid.from_rows(["..."]), [[0, 0], [0, 1]], [[0, 1], [0, 2]]))
    assert type(env).__name__ == "Env"
    env.step(np.array([A.RIGHT, A.RIGHT]))  # DHC: following is fine in any index order
    assert env.positions.tolist() == [[0, 1], [0, 2]]


def test_validator_pogema_rules():
    grid = Grid.from_rows(["...."])
    starts, goals = [[0, 0], [0, 1]], [[0, 2], [0, 3]]
    follow = [[[0, 0], [0, 1], [0, 2]], [[0, 1], [0, 2], [0, 3]]]  # 0 follows 1 at step 1
    validate_paths(grid, starts, goals, follow, True, 2)  # DHC: valid
    with pytest.raises(IllegalMoveError, match="index order"):
        validate_paths(grid, starts, goals, follow, True, 2, semantics="pogema")
    late = [[[0, 0], [0, 0], [0, 1], [0, 2]], [[0, 1], [0, 2], [0, 3], [0, 3]]]
    validate_paths(grid, starts, goals, late, True, 3, semantics="pogema")
    leaves = [[[0, 1], [0, 2], [0, 1]], [[0, 0], [0, 0], [0, 0]]]
    with pytest.raises(IllegalMoveError, match="after leaving the map"):
        validate_paths(grid, [[0, 1], [0, 0]], goals, leaves, False, 2, semantics="pogema")


def test_run_under_pogema_semantics_validates_and_records():
    inst = random_instance(Grid.from_rows(["........"] * 6), 20, seed=3, max_steps=64)
    ep = run_episode(inst, RunConfig(method="llmdr", policy="greedy"), semantics="pogema")
    doc = ep.trajectory.to_dict()
    assert doc["config"]["semantics"] == "pogema"
    validate_trajectory(doc)
    assert set(ep.result.pogema_metrics()) == {"CSR", "ISR", "SoC", "makespan"}
    with pytest.raises(ValueError, match="semantics"):
        RunConfig(semantics="soft")


# -- against POGEMA ----------------------------------------------------------------------------
@needs_pogema
def test_coordinates_on_an_asymmetric_map_both_ways():
    import pogema

    from llmdr.integrations.pogema import instance_from_config, to_grid_config

    inst = make_instance(Grid.from_rows(["...@.", ".....", "....."]), [[2, 4], [0, 0]], [[0, 0], [1, 3]], max_steps=20)
    gc = to_grid_config(inst)
    env = pogema.pogema_v0(grid_config=gc)
    env.reset()
    assert [list(p) for p in env.unwrapped.grid.get_agents_xy(ignore_borders=True)] == [[2, 4], [0, 0]]
    assert env.unwrapped.grid.get_obstacles(ignore_borders=True).tolist() == inst.grid.obstacles.astype(int).tolist()
    back = instance_from_config(gc)
    assert back.starts.tolist() == [[2, 4], [0, 0]] and back.goals.tolist() == [[0, 0], [1, 3]]
    assert back.grid == inst.grid and back.max_steps == 20
    parsed = instance_from_config(pogema.GridConfig(map=".a..#\n...A.", max_episode_steps=9))
    assert parsed.starts.tolist() == [[0, 1]] and parsed.goals.tolist() == [[1, 3]] and parsed.grid.shape == (2, 5)


def _crowded(seed=1, agents=24):
    rows = ["..........", "..@@..@...", "..........", ".@...@@...", "..........", "...@......", ".........."]
    return random_instance(Grid.from_rows(rows), agents, seed=seed, max_steps=60)


@needs_pogema
@pytest.mark.parametrize("seed", range(6))
def test_the_benchmarks_protocol_is_llmdrs_dhc_rules(seed):
    """The POGEMA benchmark's MAPF protocol (on_target "nothing", soft collisions) moves every agent as
    llmdr's dhc rules do, on dense random joint actions (swaps, vertex conflicts, chains, following)."""
    import pogema

    from llmdr import random_map
    from llmdr.env import Env
    from llmdr.integrations.pogema import to_grid_config

    inst = random_instance(random_map(12, 12, 0.2, seed=seed), 40, seed=seed, max_steps=64)
    fields = {**to_grid_config(inst).dict(), "collision_system": "soft", "on_target": "nothing"}
    ref = pogema.pogema_v0(grid_config=pogema.GridConfig(**fields))
    ref.reset()
    env, rng = Env(inst), np.random.default_rng(seed)
    for _ in range(40):
        acts = rng.integers(0, 5, size=inst.num_agents)
        ref.step(acts.tolist())
        env.step(acts)
        assert [list(p) for p in ref.unwrapped.grid.get_agents_xy(ignore_borders=True)] == env.positions.tolist()


@needs_pogema
@pytest.mark.parametrize("obs_type", ["POMAPF", "MAPF", "default"])
def test_env_and_observations_match_pogema(obs_type):
    import pogema

    from llmdr.integrations.pogema import PogemaView, pogema_observations, to_grid_config

    inst = _crowded()
    ref = pogema.pogema_v0(grid_config=to_grid_config(inst, obs_radius=3, observation_type=obs_type))
    ref_obs, _ = ref.reset()
    env, view = PogemaEnv(inst), PogemaView.of(inst, 3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        for ours, theirs in zip(pogema_observations(env, view, obs_type), ref_obs):
            if obs_type == "default":
                assert ours.dtype == theirs.dtype and np.array_equal(ours, theirs)
                continue
            assert set(ours) == set(theirs)
            for key in theirs:
                assert np.array_equal(np.asarray(ours[key]), np.asarray(theirs[key])), key
        acts = rng.integers(0, 5, size=inst.num_agents)
        ref_obs, *_ = ref.step(acts.tolist())
        env.step(acts)
        grid = ref.unwrapped.grid
        assert [list(p) for p in grid.get_agents_xy(ignore_borders=True)] == env.positions.tolist()
        assert [grid.is_active[i] for i in range(inst.num_agents)] == env.active.tolist()


@needs_pogema
def test_astar_through_llmdr_is_pogemas_astar():
    import pogema
    from pogema.a_star_policy import BatchAStarAgent

    from llmdr.integrations.pogema import to_grid_config

    inst = _crowded(seed=2, agents=16)
    ref, algo = pogema.pogema_v0(grid_config=to_grid_config(inst)), BatchAStarAgent()
    obs, _ = ref.reset()
    path = [ref.unwrapped.grid.get_agents_xy(ignore_borders=True)]
    for _ in range(inst.max_steps):
        obs, _, term, trunc, _ = ref.step(algo.act(obs))
        path.append(ref.unwrapped.grid.get_agents_xy(ignore_borders=True))
        if all(term) or all(trunc):
            break
    ep = run_episode(inst, RunConfig(method="base", policy="pogema:astar"), semantics="pogema")
    ours = np.asarray(ep.trajectory.paths).transpose(1, 0, 2).tolist()
    assert ours == [[list(p) for p in step] for step in path]


@needs_pogema
def test_rollback_reproduces_the_same_actions():
    from llmdr.integrations.pogema import policy_from_spec

    inst = _crowded(seed=4, agents=20)
    env, policy = PogemaEnv(inst), policy_from_spec("astar")
    policy.reset(inst)
    for _ in range(6):
        env.step(policy.actions(env))
    snap, state = env.snapshot(), policy.get_state()
    first = []
    for _ in range(8):
        first.append(policy.actions(env).tolist())
        env.step(np.array(first[-1]))
    for _ in range(2):  # a state restores any number of times
        env.restore(snap)
        policy.set_state(state)
        again = []
        for _ in range(8):
            again.append(policy.actions(env).tolist())
            env.step(np.array(again[-1]))
        assert again == first


@needs_pogema
def test_astar_with_llmdr_validates_under_pogema_semantics():
    inst = _crowded(seed=5, agents=28)
    # the paper's loop: the escalation's region planners do not yet know that arrived agents left
    ep = run_episode(inst, RunConfig.paper(method="llmdr", policy="pogema:astar"), semantics="pogema")
    validate_trajectory(ep.trajectory.to_dict())
    assert ep.trajectory.config["policy"] == "pogema:astar"


@needs_pogema
def test_soft_collision_fault_is_detected_and_refused():
    import pogema

    from llmdr.integrations.pogema import soft_collision_bug_present, to_grid_config

    if pogema.__version__ == "1.4.0":
        assert soft_collision_bug_present()
    with pytest.raises(ValueError, match="soft"):
        to_grid_config(_crowded(), collision_system="soft")


@needs_pogema
def test_benchmark_sets_export_and_load(tmp_path):
    from llmdr import load_instance_set
    from llmdr.integrations.pogema import WFI_WAREHOUSE_ROWS, benchmark_configs, export_set

    gcs = benchmark_configs("warehouse", 32, limit=2)
    assert [(g.seed, g.map_name, g.max_episode_steps) for g in gcs] == [(0, "wfi_warehouse", 128), (1, "wfi_warehouse", 128)]
    loaded = load_instance_set(export_set("warehouse", 32, tmp_path, limit=2))
    assert loaded.num_agents == 32 and loaded.max_steps == 128 and len(loaded) == 2
    inst = loaded.instances[0]
    assert inst.grid.shape == (33, 46)
    assert all(WFI_WAREHOUSE_ROWS[r][c] == "@" for r, c in inst.starts.tolist())
    assert all(WFI_WAREHOUSE_ROWS[r][c] == "$" for r, c in inst.goals.tolist())
    assert not np.array_equal(loaded.instances[0].starts, loaded.instances[1].starts)
    random_set = load_instance_set(export_set("random", 8, tmp_path, limit=1))
    assert random_set.instances[0].grid.height in range(17, 22)


def test_cli_run_semantics_is_recorded(tmp_path):
    import json

    from typer.testing import CliRunner

    from llmdr.cli import app

    out = tmp_path / "run.json"
    res = CliRunner().invoke(app, ["run", "--agents", "12", "--policy", "greedy", "--method", "llmdr",
                                   "--semantics", "pogema", "--out", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["config"]["semantics"] == "pogema"
    assert CliRunner().invoke(app, ["validate", str(out)]).exit_code == 0


@needs_pogema
def test_cli_export_writes_loadable_sets(tmp_path):
    from typer.testing import CliRunner

    from llmdr import load_instance_set
    from llmdr.cli import app

    res = CliRunner().invoke(app, ["pogema", "export", "--out", str(tmp_path), "--sets", "warehouse",
                                   "--agents", "32", "--limit", "1"])
    assert res.exit_code == 0, res.output
    assert len(load_instance_set(tmp_path / "pogema_warehouse_32agents.json")) == 1
    bad = CliRunner().invoke(app, ["pogema", "export", "--sets", "rooms"])
    assert bad.exit_code == 2 and "unknown" in bad.output


@needs_pogema
def test_the_readme_pogema_example_runs_as_written():
    import re
    import subprocess
    import sys
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    (code,) = [c for c in re.findall(r"```python\n(.*?)```", readme, re.S) if "from pogema" in c]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [line.split()[0] for line in lines] == ["base", "llmdr"], proc.stdout
    assert all(all(f"'{k}':" in line for k in ("CSR", "ISR", "SoC", "makespan")) for line in lines), proc.stdout


# -- plans run under the priority rule (no pogema needed) -----------------------------------------------
def test_a_plan_runs_under_the_priority_rule_with_waits_where_the_order_needs_them():
    """0 follows 1 in the plan: under POGEMA's rule 1 steps first and 0 waits a step; 1 leaves the map on its
    goal. The schedule runs through ``move_to`` with no move changed; the paper's rules keep the plan."""
    inst = make_instance(Grid.from_rows(["....."]), [[0, 0], [0, 1]], [[0, 2], [0, 4]], max_steps=20)
    plan = np.array([[0, 1], [1, 2], [2, 3], [2, 4]])
    env = PogemaEnv(inst)
    steps = env.schedule(np.array([0, 1]), plan)
    assert steps.tolist() == [[0, 1], [0, 2], [1, 3], [2, 4]]
    for row in steps[1:]:
        env.move_to(row)
    assert env.changed_moves == 0 and env.done()
    assert make_env(inst, "dhc").schedule(np.array([0, 1]), plan) is plan


def test_a_chain_waits_behind_a_higher_index_and_a_rotation_cannot_run():
    """A chain of three heading right, the lowest index in front: each follower enters the cell its leader leaves
    in the same step. The highest index in front: each follower waits one step more than the one ahead of it.
    A rotation (agents round a 2x2 block) cannot run under the rule at all: ``None``."""
    grid = Grid.from_rows(["......"])
    plan = np.array([[2, 1, 0], [3, 2, 1], [4, 3, 2], [5, 4, 3]])  # agent 0 in front, then 1, then 2
    lowest_first = make_instance(grid, [[0, 2], [0, 1], [0, 0]], [[0, 5], [0, 4], [0, 3]], max_steps=20)
    assert PogemaEnv(lowest_first).schedule(np.arange(3), plan).tolist() == plan.tolist()
    highest_first = make_instance(grid, [[0, 0], [0, 1], [0, 2]], [[0, 3], [0, 4], [0, 5]], max_steps=20)
    steps = PogemaEnv(highest_first).schedule(np.arange(3), plan[:, ::-1])
    assert steps[:, 2].tolist()[:4] == [2, 3, 4, 5] and len(steps) - 1 == 5  # the leader goes on; 1 then 0 wait
    block = make_instance(Grid.from_rows(["..", ".."]), [[0, 0], [0, 1], [1, 1], [1, 0]],
                          [[0, 1], [1, 1], [1, 0], [0, 0]], max_steps=20)
    assert PogemaEnv(block).schedule(np.arange(4), np.array([[0, 1, 3, 2], [1, 3, 2, 0]])) is None


def test_lacam_solves_dense_instances_under_pogemas_rules_with_no_move_changed():
    """LaCAM's plans run under POGEMA's rules: planned with no rotation and run with waits (before, a plan made
    for following in any order stalled there). Every episode succeeds and no move is turned into a stay."""
    grid = Grid.from_rows(["." * 16] * 16)
    for seed in range(3):
        inst = random_instance(grid, 64, seed=seed)
        episode = run_episode(inst, RunConfig(method="lacam", semantics="pogema"))
        assert episode.result.success, seed
        validate_trajectory(episode.trajectory.to_dict())
        env = PogemaEnv(inst)
        for row in np.asarray(episode.trajectory.paths).transpose(1, 0, 2)[1:]:
            env.move_to(row[:, 0] * env.width + row[:, 1])
        assert env.changed_moves == 0


def test_the_moves_of_an_agent_that_left_the_map_are_dropped_from_a_schedule():
    """Agent 1 has arrived (off the map), but the plan has it pass through cell 1 before agent 0 enters it: its
    moves are moot under POGEMA's rules, so agent 0 does not wait for it (it would wait for ever)."""
    env = pogema_env_for([".....", "..@.."], [[0, 0], [0, 1]], [[0, 3], [0, 2]])
    env.step(np.array([A.STAY, A.RIGHT]))  # 1 arrives on (0, 2) and leaves the map
    assert env.active.tolist() == [True, False]
    plan = np.array([[0, 2], [0, 1], [1, 6], [2, 6], [3, 6]])  # 1 goes back to cell 1, then down to cell 6
    assert env.schedule(np.array([0, 1]), plan).tolist() == [[0, 2], [1, 2], [2, 2], [3, 2]]
