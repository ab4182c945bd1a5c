"""Hand-made deadlocks: greedy alone fails, greedy + LLMDR (rule engine) succeeds, validated."""

import numpy as np
import pytest

from llmdr import (
    DeadlockGroup,
    Env,
    GreedyPolicy,
    Grid,
    NoDetector,
    RuleDetector,
    RunConfig,
    Strategy,
    build_window,
    make_instance,
    rollout,
    run_episode,
    validate_paths,
)
from llmdr.detection import deadlocked_mask, revisits

CORRIDOR_WITH_POCKET = (
    [".......", "@@@.@@@"],
    [[0, 0], [0, 6]],
    [[0, 6], [0, 0]],
)
ROTATION_2X2 = (
    ["..", ".."],
    [[0, 0], [0, 1], [1, 0], [1, 1]],
    [[1, 1], [1, 0], [0, 1], [0, 0]],
)
DOORWAY = (
    ["...", "@.@", "...", "..."],
    [[1, 1], [0, 1]],
    [[1, 1], [3, 1]],
)


def check(episode, instance):
    t = episode.trajectory
    validate_paths(instance.grid, instance.starts, instance.goals, t.paths, t.success, t.steps)


@pytest.mark.parametrize("case", [CORRIDOR_WITH_POCKET, ROTATION_2X2, DOORWAY], ids=["pocket", "rotation", "doorway"])
def test_greedy_fails_and_llmdr_solves(case):
    rows, starts, goals = case
    inst = make_instance(Grid.from_rows(rows), starts, goals, max_steps=64)
    base = run_episode(inst, RunConfig(method="base"))
    check(base, inst)
    assert not base.result.success and base.result.steps == 64
    fixed = run_episode(inst, RunConfig(method="llmdr"))
    check(fixed, inst)
    assert fixed.result.success
    assert fixed.result.deadlocks >= 1
    assert fixed.trajectory.events and fixed.trajectory.events[0]["decided_by"] == "rules"


def test_no_detector_reproduces_the_base_policy():
    rows, starts, goals = CORRIDOR_WITH_POCKET
    inst = make_instance(Grid.from_rows(rows), starts, goals, max_steps=40)
    base = run_episode(inst, RunConfig(method="base"))
    none = run_episode(inst, RunConfig(method="llmdr", detector="none", early_replan=False, pace=False))
    assert none.trajectory.paths == base.trajectory.paths
    assert none.result.detection_loops == 3  # 40 steps in plans of 16
    paced = run_episode(inst, RunConfig(method="llmdr", detector="none", early_replan=False))
    assert paced.trajectory.paths == base.trajectory.paths  # cut before each lost step, same moves
    assert paced.result.detection_loops > 3
    replanned = run_episode(inst, RunConfig(method="llmdr", detector="none", pace=False))
    assert replanned.trajectory.paths == base.trajectory.paths
    # cut where agent 1 stops (step 2) and where agent 0 stops (step 3), then whole plans: 2, 3, 19, 35
    assert replanned.result.detection_loops == 5


def test_rule_engine_groups_and_solution_on_the_corridor():
    rows, starts, goals = CORRIDOR_WITH_POCKET
    inst = make_instance(Grid.from_rows(rows), starts, goals)
    env = Env(inst)
    policy = GreedyPolicy()
    first = build_window(rollout(env, policy, 4), env.goals, 4)
    assert RuleDetector().detect(first).groups == ()  # they are still approaching each other
    window = build_window(rollout(env, policy, 16), env.goals, 4)
    assert window.agent_ids.tolist() == [0, 1]
    assert window.positions.shape == (2, 5, 2)
    assert window.positions[:, 0].tolist() == [[0, 3], [0, 4]]
    det = RuleDetector().detect(window)
    # they stall facing each other; both goals are within 8: radiation
    assert det.groups == (DeadlockGroup((0, 1), Strategy.RADIATION),)


def test_lone_agent_behind_a_parked_one_gets_leader_with_the_arrived_agent():
    rows, starts, goals = DOORWAY
    inst = make_instance(Grid.from_rows(rows), starts, goals)
    env = Env(inst)
    window = build_window(rollout(env, GreedyPolicy(), 8), env.goals, 4)
    det = RuleDetector().detect(window)
    # agent 1 is the only deadlocked agent; arrived agent 0 joins its group: leader
    assert det.groups == (DeadlockGroup((0, 1), Strategy.LEADER),)


def test_wandering_is_a_deadlock_and_steady_progress_is_not():
    assert revisits(np.array([[0, 0], [0, 1], [0, 0]]))
    assert not revisits(np.array([[0, 0], [0, 0], [0, 1]]))
    grid = Grid.from_rows(["....."])
    inst = make_instance(grid, [[0, 0], [0, 4]], [[0, 3], [0, 4]])
    env = Env(inst)
    window = build_window(rollout(env, GreedyPolicy(), 4), env.goals, 2)
    assert deadlocked_mask(window).tolist() == [False, False]


def test_snapshot_restores_the_look_ahead_exactly():
    rows, starts, goals = ROTATION_2X2
    inst = make_instance(Grid.from_rows(rows), starts, goals)
    env = Env(inst)
    policy = GreedyPolicy(noise=0.5, seed=3)
    snap = env.snapshot()
    first = rollout(env, policy, 6)
    env.restore(snap)
    second = rollout(env, policy, 6)
    assert np.array_equal(first.positions, second.positions)


def test_llmdr_on_random_instances_is_always_valid():
    from llmdr import random_instance, random_map

    for seed in range(4):
        inst = random_instance(random_map(12, 12, 0.2, seed), 12, seed=seed, max_steps=96)
        for method in ("base", "llmdr", "pibt", "shield"):
            ep = run_episode(inst, RunConfig(method=method, policy="greedy:noise=0.1"))
            check(ep, inst)


def test_config_is_recorded_and_validated():
    rows, starts, goals = DOORWAY
    inst = make_instance(Grid.from_rows(rows), starts, goals, max_steps=30)
    cfg = RunConfig(method="llmdr", detection_window=2, plan_length=8, seed=4)
    ep = run_episode(inst, cfg, detector=NoDetector())
    # what ran: the policy's resolved spec (seed, temperature) and the detector object actually passed
    assert ep.trajectory.config == {**cfg.to_dict(), "policy": "greedy:seed=4,temperature=0.5", "detector": "none"}
    with pytest.raises(ValueError, match="plan_length"):
        RunConfig(detection_window=8, plan_length=4)
    with pytest.raises(ValueError, match="method"):
        RunConfig(method="magic")


def test_one_resolver_reused_gives_the_same_episodes_and_its_settings_are_recorded():
    from llmdr import StrategizedPibt, random_instance, warehouse_map

    inst = random_instance(warehouse_map("warehouse-10-20-10-2-1"), 48, seed=7, max_steps=512)
    resolver = StrategizedPibt(block_cost=3.0, escalate=True, memory=25)
    cfg = RunConfig(method="llmdr", policy="greedy")
    first, second = (run_episode(inst, cfg, resolver=resolver) for _ in range(2))
    assert first.result.deadlocks > 0  # the resolver's strike memory is used in this episode
    assert first.trajectory.paths == second.trajectory.paths  # nothing leaks from one episode to the next
    recorded = first.trajectory.config
    assert (recorded["block_cost"], recorded["escalate"], recorded["memory"]) == (3.0, True, 25)
    fresh = run_episode(inst, RunConfig(method="llmdr", policy="greedy", block_cost=3.0, memory=25))
    assert fresh.trajectory.paths == first.trajectory.paths  # the config alone reproduces the run


def test_paper_mode_switches_every_extension_off():
    cfg = RunConfig.paper(plan_length=16)
    assert cfg.is_paper and cfg.extensions == ()
    assert (cfg.early_replan, cfg.resolve_steps, cfg.block_cost, cfg.escalate) == (False, 16, 0.0, False)
    assert RunConfig.paper(escalate=True).extensions == ("escalate",)
    assert RunConfig().extensions == ("early_replan", "resolve_steps", "block_cost", "escalate", "complete", "pace")
    assert RunConfig.paper().pace is False


def test_every_active_agent_step_has_one_decider():
    from llmdr import random_instance, warehouse_map

    inst = random_instance(warehouse_map("warehouse-10-20-10-2-1"), 48, seed=7, max_steps=512)
    ep = run_episode(inst, RunConfig(method="llmdr", policy="greedy"))
    counts = ep.result.extra["decisions"]
    paths = np.asarray(ep.trajectory.paths)
    active = int((paths[:, :-1] != np.asarray(inst.goals)[:, None, :]).any(axis=2).sum())
    assert sum(counts.values()) == active and ep.deciders.shape == (48, ep.result.steps)
    assert counts["policy"] > 0.9 * active and counts["lead"] > 0 and counts["solver"] == 0
    pibt = run_episode(inst, RunConfig(method="pibt")).result.extra["decisions"]
    assert pibt["solver"] == sum(pibt.values()) > 0
