"""Methods that decide one step at a time: the policy alone, the policy shielded by PIBT, plain PIBT.

Every method is a small object with one contract (:class:`Method`): ``run`` drives the
environment from its current state until success or ``max_steps`` and hands every
executed step to the :class:`~llmdr.recording.Recorder`. The LLMDR loop is the method
:class:`llmdr.runner.LlmdrMethod`; :func:`llmdr.registry.make_method` picks one by name.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from llmdr.env import Env
from llmdr.pibt import PibtPriorities, order_by_distance, pibt_step
from llmdr.policies import Policy, greedy_actions
from llmdr.recording import Recorder
from llmdr.types import IntArray


@runtime_checkable
class Method(Protocol):
    """One way of running an episode.

    Attributes:
        name: the method's name (``RunConfig.method``).
        uses_policy: whether ``run`` needs the base policy (plain PIBT does not).
        uses_detector: whether it asks a deadlock detector (only the LLMDR loop does).
    """

    name: str
    uses_policy: bool
    uses_detector: bool

    def run(self, env: Env, policy: Policy | None, rec: Recorder, max_steps: int) -> None:
        """Drive ``env`` until every agent is on its goal or ``max_steps``, recording each step in ``rec``."""


def _running(env: Env, max_steps: int) -> bool:
    return env.step_count < max_steps and not env.done()


class BaseMethod:
    """The base policy alone: its argmax action every step, the environment's rules settle conflicts."""

    name = "base"
    uses_policy = True
    uses_detector = False

    def run(self, env: Env, policy: Policy | None, rec: Recorder, max_steps: int) -> None:
        assert policy is not None
        while _running(env, max_steps):
            env.step(greedy_actions(policy.action_probs(env)))
            rec.add(env.positions)


class _PibtStepper:
    """PIBT every step with dynamic priorities seeded per run; subclasses give each agent's action order."""

    name = ""
    uses_policy = True
    uses_detector = False
    decider = "policy"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def order(self, env: Env, policy: Policy | None, rng: np.random.Generator) -> IntArray:
        """``(num_agents, 5)`` actions, preferred first."""
        raise NotImplementedError

    def run(self, env: Env, policy: Policy | None, rec: Recorder, max_steps: int) -> None:
        priorities = PibtPriorities(env.num_agents, self.seed)
        rng = np.random.default_rng(self.seed)
        while _running(env, max_steps):
            order = self.order(env, policy, rng)
            prio = priorities.update(env.at_goal())
            env.move_to(pibt_step(env.neighbours, env.flat_positions, prio, order))
            rec.add(env.positions, self.decider)


class ShieldMethod(_PibtStepper):
    """The base policy's action order made collision-free by PIBT every step."""

    name = "shield"

    def order(self, env: Env, policy: Policy | None, rng: np.random.Generator) -> IntArray:
        assert policy is not None
        return np.argsort(-policy.action_probs(env), axis=1, kind="stable")


class PibtMethod(_PibtStepper):
    """Plain PIBT: shortest-path action order (random ties), no policy."""

    name = "pibt"
    uses_policy = False
    decider = "solver"

    def order(self, env: Env, policy: Policy | None, rng: np.random.Generator) -> IntArray:
        return order_by_distance(env.distances.after_actions(env.positions, env.neighbours), rng)
