"""Methods that decide one step at a time: the policy alone, the policy shielded by PIBT, plain PIBT;
and LaCAM, which plans the whole episode first and then executes the plan step by step.

Every method is a small object with one contract (:class:`Method`): ``run`` drives the
environment from its current state until success or ``max_steps`` and hands every
executed step to the :class:`~llmdr.recording.Recorder`. The LLMDR loop is the method
:class:`llmdr.runner.LlmdrMethod`; :func:`llmdr.registry.make_method` picks one by name.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from llmdr.env import Env
from llmdr.lacam import LacamResult, runnable
from llmdr.lacam import solve as lacam_solve
from llmdr.pibt import PibtPriorities, on_map_step, order_by_distance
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
            env.move_to(on_map_step(env, prio, order, {}))  # agents that left the map (POGEMA's) block no one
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


class LacamMethod:
    """LaCAM (:mod:`llmdr.lacam`) plans all agents from the current state, then the plan runs step
    by step through the environment (up to ``max_steps``). Without a plan (``unsolvable`` or
    ``timeout``) every agent stays put until ``max_steps``, so the episode fails with EL = ``max_steps``.

    Records ``result.extra["lacam"] = {"status", "nodes", "seconds", "refined", "implementation"}``
    (``compiled`` or ``python``, see :mod:`llmdr.lacam`).

    Args:
        time: seconds for the first solution.
        refine: extra seconds of LaCAM* refinement of the makespan.
        seed: seed of LaCAM's tie breaks.
        name: the method spec it runs as (``RunConfig.method``, e.g. ``lacam:time=2``).
    """

    uses_policy = False
    uses_detector = False
    decider = "solver"

    def __init__(self, time: float = 5.0, refine: float = 0.0, seed: int = 0, name: str = "lacam") -> None:
        self.time, self.refine, self.seed, self.name = float(time), float(refine), seed, name

    def plan(self, env: Env) -> LacamResult:
        """LaCAM's result from ``env``'s current state, its plan as the environment's rules run it (under POGEMA's,
        planned with no rotation and run with waits where the priority rule needs them: :func:`llmdr.lacam.runnable`)."""
        agents = np.arange(env.num_agents)
        return runnable(env, agents, lacam_solve(env.neighbours, env.flat_positions, env.goal_flat, env.distances.rows(),
                                                 time_limit=self.time, seed=self.seed, refine=self.refine,
                                                 rotations=not env.follow_lower_only))

    def run(self, env: Env, policy: Policy | None, rec: Recorder, max_steps: int) -> None:
        result = self.plan(env)
        rec.note("lacam", {"status": result.status, "nodes": result.nodes, "seconds": round(result.seconds, 6),
                           "refined": result.refined, "implementation": result.implementation})
        steps = result.plan[1:] if result.plan is not None else np.zeros((0, env.num_agents), dtype=np.int64)
        for nxt in steps:
            if not _running(env, max_steps):
                return
            env.move_to(nxt)
            rec.add(env.positions, self.decider)
        while _running(env, max_steps):  # no plan: everyone waits
            env.move_to(env.flat_positions)
            rec.add(env.positions, self.decider)
