"""The ``pace`` extension: the agent that sets the reachable makespan is not delayed by the resolution,
and an accepted plan is cut before such an agent loses a step."""

from __future__ import annotations

import numpy as np

from llmdr import Grid, RunConfig, make_instance, run_episode, validate_paths
from llmdr.detection import ExecutionPlan, makespan_onset
from llmdr.env import Env
from llmdr.strategies import StrategizedPibt
from llmdr.types import Action, Role


def _plan(distances: list[list[int]]) -> ExecutionPlan:
    d = np.asarray(distances, dtype=np.int64)  # (T + 1, N)
    steps, n = d.shape
    pos = np.zeros((steps, n, 2), dtype=np.int64)
    return ExecutionPlan(10, pos, np.zeros((steps - 1, n), dtype=np.int64), d == 0, d)


def test_makespan_onset_is_the_step_before_the_first_lost_step_beyond_the_window():
    # agent 0 sets the makespan (10 + 6); it waits at plan step 6 (distance 1 stays 1 after step 5)
    plan = _plan([[6, 2], [5, 1], [4, 0], [3, 0], [2, 0], [1, 0], [1, 0], [0, 0]])
    assert makespan_onset(plan, 4) == 5
    # a loss inside the window is the detector's; a loss of an agent with slack costs nothing
    assert makespan_onset(_plan([[6, 0], [6, 0], [5, 0], [4, 0], [3, 0], [2, 0], [1, 0], [0, 0]]), 4) is None
    assert makespan_onset(_plan([[6, 1], [5, 1], [4, 1], [3, 1], [2, 1], [1, 1], [0, 0]]), 4) is None
    # an agent that waits long enough sets the makespan itself: 2 + 5 > 6 at plan step 5
    assert makespan_onset(_plan([[6, 2], [5, 2], [4, 2], [3, 2], [2, 2], [1, 2], [0, 2]]), 4) == 4


def _corridor_env() -> Env:
    # agent 0 (goal far east) sets the makespan; agent 1 is parked near its own goal
    inst = make_instance(Grid.from_rows(["........"]), [[0, 2], [0, 0]], [[0, 7], [0, 1]], max_steps=32)
    return Env(inst)


def _probs(env: Env, prefer: dict[int, Action]) -> np.ndarray:
    probs = np.full((env.num_agents, 5), 0.05)
    for agent, action in prefer.items():
        probs[agent, action] = 0.8
    return probs


def test_the_critical_agent_is_led_where_the_policy_would_make_it_lose_a_step():
    probs = None
    moves = {}
    for pace in (False, True):
        env = _corridor_env()
        resolver = StrategizedPibt(pace=pace)
        resolver.start(env, [])
        probs = _probs(env, {0: Action.LEFT, 1: Action.RIGHT})  # the policy walks agent 0 away from its goal
        moves[pace] = resolver.step(env, probs)
        roles = resolver.roles()
        assert (roles == {0: Role.LEAD}) if pace else roles == {}
    width = 8
    assert moves[False][0] == 0 * width + 1  # the policy's move: one step west, a step of makespan lost
    assert moves[True][0] == 0 * width + 3  # led east along its shortest path


def test_a_critical_agent_whose_policy_move_is_good_stays_the_policys():
    env = _corridor_env()
    resolver = StrategizedPibt(pace=True)
    resolver.start(env, [])
    nxt = resolver.step(env, _probs(env, {0: Action.RIGHT, 1: Action.STAY}))
    assert resolver.roles() == {} and nxt[0] == 3


def test_pace_shortens_the_pocket_corridor_and_every_move_is_legal():
    inst = make_instance(Grid.from_rows([".......", "@@@.@@@"]), [[0, 0], [0, 6]], [[0, 6], [0, 0]], max_steps=64)
    runs = {pace: run_episode(inst, RunConfig(method="llmdr", pace=pace)) for pace in (False, True)}
    for ep in runs.values():
        t = ep.trajectory
        validate_paths(inst.grid, inst.starts, inst.goals, t.paths, t.success, t.steps)
        assert ep.result.success
    assert runs[True].result.steps < runs[False].result.steps
    assert runs[True].trajectory.config["pace"] and not runs[False].trajectory.config["pace"]
