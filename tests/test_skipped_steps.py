"""A plan of everyone decides every move: the loop then neither runs the PIBT search nor asks the policy,
and the episode is the one it would be otherwise."""

from typing import Any

import numpy as np

from llmdr import (
    Env,
    Grid,
    RunConfig,
    StrategizedPibt,
    make_instance,
    make_policy,
    random_instance,
    run_episode,
    validate_paths,
    warehouse_map,
)
from llmdr.instance import Instance
from llmdr.policies import skip_step
from llmdr.scripts import Scripts
from llmdr.types import FloatArray


class Counted:
    """The wrapped policy's calls counted; ``skip`` passed through only with ``skips``."""

    def __init__(self, policy: Any, skips: bool) -> None:
        self.policy, self.name, self.calls = policy, policy.name, 0
        if skips:
            self.skip = lambda env: skip_step(self.policy, env)

    def reset(self, instance: Instance) -> None:
        self.policy.reset(instance)

    def action_probs(self, env: Env) -> FloatArray:
        self.calls += 1
        return self.policy.action_probs(env)

    def get_state(self) -> Any:
        return self.policy.get_state()

    def set_state(self, state: Any) -> None:
        self.policy.set_state(state)


def untimed(doc: Any) -> Any:
    """``doc`` without its ``seconds`` entries (LaCAM's time, not its plan)."""
    if isinstance(doc, dict):
        return {k: untimed(v) for k, v in doc.items() if k != "seconds"}
    if isinstance(doc, list):
        return [untimed(v) for v in doc]
    return doc


class SearchEveryStep(StrategizedPibt):
    """The resolver without its shortcut: every step through the PIBT search."""

    def fixed_step(self, env: Env) -> None:
        return None


def test_a_plan_of_everyone_skips_the_policy_and_the_search_with_the_same_episode():
    """256 agents on the warehouse (LaCAM plans everyone for most of the episode): the same trajectory and
    roles with the skip hook, without it, and with the search at every step; fewer policy calls with it."""
    inst = random_instance(warehouse_map(), 256, seed=1000)
    config = RunConfig(method="llmdr", policy="learned", detector="rules")
    runs = {}
    for name, skips, resolver in (("skip", True, None), ("ask", False, None), ("search", True, SearchEveryStep())):
        policy = Counted(make_policy("learned"), skips)
        episode = run_episode(inst, config, policy=policy, resolver=resolver)
        t = episode.trajectory
        validate_paths(inst.grid, inst.starts, inst.goals, t.paths, t.success, t.steps)
        runs[name] = (episode, policy.calls)
    (skip, skip_calls), (ask, ask_calls), (search, _) = runs["skip"], runs["ask"], runs["search"]
    assert skip.result.success
    for other in (ask, search):
        assert other.trajectory.paths == skip.trajectory.paths
        assert untimed(other.trajectory.events) == untimed(skip.trajectory.events)
        assert other.result.extra.get("decisions") == skip.result.extra.get("decisions")
    planned = sum(n["steps"] for e in skip.trajectory.events for n in e["info"].get("resolver", {}).get("knots", [])
                  if n.get("trigger") and n["status"] == "solved")
    assert planned > 0 and ask_calls - skip_calls >= planned // 2


def test_scripted_cells_in_conflict_are_left_to_the_search():
    """Two scripts into one cell, or a swap: no shortcut, the scripts untouched."""
    inst = make_instance(Grid.from_rows(["....."]), [[0, 1], [0, 2]], [[0, 2], [0, 1]], max_steps=8)
    env = Env(inst)
    for scripts in ({0: [2, 3], 1: [2, 2]}, {0: [2], 1: [1]}, {0: [3], 1: [3]}):
        resolver = StrategizedPibt()
        resolver._scripts = Scripts.from_dict(scripts, 2)
        assert resolver.decides_all(env)
        assert resolver.fixed_step(env) is None and resolver._scripts.as_dict() == scripts
    resolver = StrategizedPibt()
    resolver._scripts = Scripts.from_dict({0: [0, 0], 1: [3]}, 2)
    assert resolver.fixed_step(env).tolist() == [0, 3] and resolver._scripts.as_dict() == {0: [0]}
    assert not resolver.decides_all(env)  # agent 1's script has ended: the policy is needed again


def test_a_skipped_step_moves_the_priorities_on_as_a_call_would():
    inst = random_instance(warehouse_map(), 32, seed=3)
    asked, skipped = make_policy("learned"), make_policy("learned")
    env = Env(inst)
    for p in (asked, skipped):
        p.reset(inst)
        p.action_probs(env)
    env.step(np.zeros(32, dtype=np.int64) + 2)
    asked.action_probs(env)
    assert skipped.skip(env)
    a, s = asked.get_state(), skipped.get_state()
    assert a.step == s.step == env.step_count and np.array_equal(a.values, s.values)
    env.step(np.zeros(32, dtype=np.int64))
    assert np.array_equal(asked.action_probs(env), skipped.action_probs(env))
