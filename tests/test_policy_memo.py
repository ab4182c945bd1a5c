"""The local policy's memo: a window already evaluated at a step is not evaluated again, and the
outputs are those of a policy without the memo."""

from __future__ import annotations

import numpy as np
import pytest

from llmdr import RunConfig, make_policy, random_instance, run_episode, warehouse_map
from llmdr.env import Env, make_env


def _counting(memo: bool):
    policy = make_policy("learned")
    policy.memo = memo
    inner, rows = policy.backend, []

    def backend(obs):
        rows.append(len(obs))
        return inner(obs)

    policy.backend = backend
    return policy, rows


def test_a_replayed_state_reuses_every_row_and_a_changed_agent_is_evaluated_again():
    inst = random_instance(warehouse_map(), 24, seed=3, max_steps=64)
    policy, rows = _counting(memo=True)
    plain, _ = _counting(memo=False)
    env = Env(inst)
    for p in (policy, plain):
        p.reset(inst)
    snap, state = env.snapshot(), policy.get_state()
    first = policy.action_probs(env)
    env.step(np.argmax(first, axis=1))
    policy.action_probs(env)
    env.restore(snap)
    policy.set_state(state)
    assert np.array_equal(policy.action_probs(env), first)
    assert rows[0] == 24 and len(rows) == 2  # the replayed state: no row evaluated again
    moved = np.argmax(first, axis=1)
    moved[0] = 0  # agent 0 stays where the look-ahead moved it: its window (and its neighbours') change
    env.step(moved)
    out = policy.action_probs(env)
    assert 0 < rows[-1] < 24
    plain.set_state(policy.get_state())
    assert np.allclose(out, plain.probs(plain.observe(env), env.step_count), atol=1e-6)


def test_episodes_are_the_same_with_and_without_the_memo():
    inst = random_instance(warehouse_map(), 48, seed=11, max_steps=256)
    for method in ("base", "llmdr"):
        runs = {}
        for memo in (False, True):
            policy, rows = _counting(memo)
            ep = run_episode(inst, RunConfig(method=method, policy="learned"), policy=policy)
            runs[memo] = (ep.trajectory.paths, sum(rows))
        assert runs[True][0] == runs[False][0]
        assert runs[True][1] < 0.8 * runs[False][1]  # parked agents' windows do not change from step to step


@pytest.mark.parametrize("semantics", ["dhc", "pogema"])
def test_outputs_found_by_what_a_window_is_made_of_equal_those_of_every_window_evaluated(monkeypatch, semantics):
    """The compiled path looks agents up by their window's make-up, then windows by their bytes; on states that
    come back (a rolled-back look-ahead, parked agents, POGEMA-style hidden agents) its probabilities are those of
    evaluating every window, bit for bit, and fewer rows reach the network; the NumPy path (LLMDR_OBS=python)
    gives them too."""
    inst = random_instance(warehouse_map(), 40, seed=5, max_steps=64)
    policy, rows = _counting(memo=True)
    plain, plain_rows = _counting(memo=False)
    env = make_env(inst, semantics)  # POGEMA's: agents that arrive leave the map and are not drawn
    rng = np.random.default_rng(0)
    for p in (policy, plain):
        p.reset(inst)
    saved = (env.snapshot(), policy.get_state())
    for t in range(15):
        if t % 4 == 3:  # roll back three steps, as a look-ahead that found a deadlock
            env.restore(saved[0])
            policy.set_state(saved[1])
        if t % 4 == 0:
            saved = (env.snapshot(), policy.get_state())
        state = policy.get_state()
        got = policy.action_probs(env)
        plain.set_state(state)
        assert np.array_equal(got, plain.action_probs(env))
        env.step(np.where(rng.random(40) < 0.3, 0, np.argmax(got, axis=1)))
    assert sum(rows) < 0.7 * sum(plain_rows)
    with monkeypatch.context() as m:
        m.setenv("LLMDR_OBS", "python")
        twin, _ = _counting(memo=True)
        twin.reset(inst)
        twin.set_state(policy.get_state())
        plain.set_state(policy.get_state())
        assert np.array_equal(twin.action_probs(env), plain.action_probs(env))


def test_the_lookup_of_windows_by_their_bytes_stays_on_only_while_it_finds_enough():
    from llmdr.learned.local_policy import SEEN_RATE, SEEN_TRIAL, SeenTrial

    paying, idle = SeenTrial(), SeenTrial()
    for t in range(SEEN_TRIAL + 1):
        paying.count(100, 0 if t == 0 else int(100 * SEEN_RATE) + 1)  # the first call finds nothing: not counted
        idle.count(100, int(100 * SEEN_RATE) - 1)
    assert paying.on and not idle.on
