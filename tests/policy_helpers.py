"""Helpers shared by the policy tests."""

from __future__ import annotations

import numpy as np

from llmdr.env import Env
from llmdr.instance import Instance
from llmdr.policies import Policy


def assert_rollback_reproduces(policy: Policy, inst: Instance, warm: int = 3, steps: int = 4) -> None:
    """After ``warm`` steps, ``steps`` more (each call asked twice: a repeated call must not advance
    the policy) are reproduced exactly once the environment and the policy's state are restored."""
    policy.reset(inst)
    env = Env(inst)
    for _ in range(warm):
        env.step(np.argmax(policy.action_probs(env), axis=1))
    snap, state = env.snapshot(), policy.get_state()

    def roll() -> list[np.ndarray]:
        out = []
        for _ in range(steps):
            out.append(policy.action_probs(env))
            np.testing.assert_array_equal(policy.action_probs(env), out[-1])
            env.step(np.argmax(out[-1], axis=1))
        return out

    first = roll()
    env.restore(snap)
    policy.set_state(state)
    for a, b in zip(first, roll()):
        np.testing.assert_array_equal(a, b)
