"""The LLMDR loop (Section IV) as a method, and running one episode with given objects.

The LLMDR loop, repeated until success or ``max_steps``:

1. from a snapshot, roll the base policy forward ``plan_length`` steps (the plan);
2. candidates: agents off their goal during the plan and agents in the 9x9 square
   around one of them; the window is the plan's first ``detection_window`` steps;
3. the detector returns deadlock groups;
4. no group: the plan stands as executed (with ``early_replan``, our extension, only up
   to the step at which an agent newly stalls, so the next window sees the stall at
   once; the plan beyond the window is then simulated only when the window shows no
   deadlock, so candidates come from the window's steps); otherwise roll back and run
   ``resolve_steps`` steps of strategized PIBT (``plan_length`` in the paper; our
   default 4), re-deriving roles and moves every step.

:func:`run_with` runs one episode with objects that are already built (a method, a
policy); building them from spec strings is :mod:`llmdr.registry`'s job, and
:func:`llmdr.api.run_episode` does both.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from llmdr.detection import DeadlockDetector, Detection, ExecutionPlan, build_window, makespan_onset, stall_onset
from llmdr.env import Env, EnvSnapshot, make_env
from llmdr.events import Event
from llmdr.instance import Instance, lower_bound
from llmdr.methods import Method
from llmdr.policies import CheckedPolicy, Policy, apply_seed, greedy_actions, skip_step
from llmdr.recording import Recorder, decision_counts
from llmdr.results import EpisodeResult, RunConfig, Trajectory
from llmdr.strategies import Resolver, StrategizedPibt, fixed_step, plan_between
from llmdr.types import DECIDER_CODE, ROLE_DECIDER, FloatArray, IntArray, Role


@dataclass
class Episode:
    """A finished episode: its metrics, its full trajectory, and who decided each move.

    Attributes:
        deciders: ``(num_agents, T)`` codes into :data:`~llmdr.types.DECIDERS` of who decided
            each agent's move at steps ``1..T`` (counts are in ``result.extra["decisions"]``).
    """

    result: EpisodeResult
    trajectory: Trajectory
    deciders: npt.NDArray[np.int8] | None = None


def rollout(env: Env, policy: Policy, steps: int, prefix: ExecutionPlan | None = None) -> ExecutionPlan:
    """Run the policy's argmax actions for up to ``steps`` steps (stops at success).

    Args:
        env: the environment, at the plan's start state.
        policy: the base policy, with its hidden state at the plan's start.
        steps: plan length.
        prefix: steps already simulated from this same state (a plan's unexecuted
            remainder); the roll-out resumes from its end instead of repeating them.
    """
    if prefix is not None:
        env.restore(EnvSnapshot(prefix.positions[-1].copy(), prefix.start_step + prefix.length))
        policy.set_state(prefix.policy_states[-1])
    start = prefix.start_step if prefix is not None else env.step_count
    positions = list(prefix.positions) if prefix is not None else [env.positions.copy()]
    actions: list[IntArray] = list(prefix.actions) if prefix is not None else []
    at_goal = list(prefix.at_goal) if prefix is not None else [env.at_goal()]
    dist = list(prefix.goal_distance) if prefix is not None else [env.distances.of(env.positions)]
    states = list(prefix.policy_states) if prefix is not None else [policy.get_state()]
    probs = list(prefix.probs) if prefix is not None else []
    while len(actions) < steps and not at_goal[-1].all():
        probs.append(policy.action_probs(env))
        act = greedy_actions(probs[-1])
        env.step(act)
        actions.append(act)
        positions.append(env.positions.copy())
        at_goal.append(env.at_goal())
        dist.append(env.distances.of(env.positions))
        states.append(policy.get_state())
    empty = np.zeros((0, env.num_agents), dtype=np.int64)
    return ExecutionPlan(start, np.stack(positions), np.stack(actions) if actions else empty,
                         np.stack(at_goal), np.stack(dist), tuple(states), tuple(probs))


@dataclass(frozen=True)
class FirstProbs:
    """The policy's ``(num_agents, 5)`` output at a state the look-ahead started from, and its
    hidden state after giving it."""

    probs: FloatArray
    state_after: Any


@dataclass(frozen=True)
class LoopSettings:
    """The LLMDR loop's own settings (see :class:`~llmdr.results.RunConfig`)."""

    detection_window: int = 4
    plan_length: int = 16
    early_replan: bool = True
    resolve_steps: int = 4
    pace: bool = True

    @classmethod
    def from_config(cls, config: RunConfig) -> LoopSettings:
        steps = config.resolve_steps if config.resolve_steps is not None else config.plan_length
        return cls(config.detection_window, config.plan_length, config.early_replan, steps, config.pace)


PROGRESS = "progress"
"""``decided_by`` of a resolution that no detector started: the resolver's progress check fixed a plan of
every agent between look-aheads, or a shorter one in place of a running plan of everyone (``progress+lacam``;
see :meth:`StrategizedPibt.plan_between`)."""


class LlmdrMethod:
    """The LLMDR loop: look ahead with the policy, detect deadlocks, resolve them with the resolver.

    Args:
        detector: decides which agents are deadlocked and the strategy of each group.
        resolver: turns the groups into collision-free moves (reset at each episode).
        settings: window, plan and resolution lengths, early replanning.
    """

    name = "llmdr"
    uses_policy = True
    uses_detector = True

    def __init__(self, detector: DeadlockDetector, resolver: Resolver, settings: LoopSettings) -> None:
        self.detector = detector
        self.resolver = resolver
        self.settings = settings

    @classmethod
    def from_config(cls, config: RunConfig, detector: DeadlockDetector, resolver: Resolver | None = None) -> LlmdrMethod:
        """The loop of ``config``; the resolver defaults to :class:`StrategizedPibt` with ``config``'s settings."""
        if resolver is None:
            resolver = StrategizedPibt(config.block_cost, config.escalate, config.memory, config.seed, config.complete,
                                       config.pace)
        else:
            apply_seed(resolver, config.seed)
        return cls(detector, resolver, LoopSettings.from_config(config))

    def run(self, env: Env, policy: Policy | None, rec: Recorder, max_steps: int) -> None:
        assert policy is not None
        self.resolver.reset()
        carry: ExecutionPlan | None = None
        while env.step_count < max_steps and not env.done():
            carry = self._loop(env, policy, rec, max_steps, carry)

    def _loop(self, env: Env, policy: Policy, rec: Recorder, max_steps: int,
              carry: ExecutionPlan | None) -> ExecutionPlan | None:
        """One detection loop; returns the unexecuted remainder of an accepted plan (or ``None``)."""
        s = self.settings
        horizon = min(s.plan_length, max_steps - env.step_count)
        if plan_between(self.resolver, env):  # the team lags with no deadlock in sight: a plan of everyone runs
            rec.event(self._resolve(env, policy, rec, 0, max_steps, self._progress_event(env, rec)))
            return None
        snap, hidden = env.snapshot(), policy.get_state()
        # with early_replan the plan beyond the window is only simulated if it will be executed
        plan = rollout(env, policy, min(s.detection_window, horizon) if s.early_replan else horizon, carry)
        if env.done():
            rec.detection({})
            rec.extend(plan.positions[1:])
            return None
        window = build_window(plan, env.goals, s.detection_window)
        det = self.detector.detect(window) if window.num_candidates else Detection((), self.detector.name)
        rec.detection(det.info)
        if not det.groups:
            return self._accept(env, policy, rec, rollout(env, policy, horizon, plan))
        env.restore(snap)
        policy.set_state(hidden)
        self.resolver.start(env, det.groups)
        event = self._event(env, rec, window.agent_ids, det)
        first = FirstProbs(plan.probs[0], plan.policy_states[1]) if plan.probs else None
        rec.event(self._resolve(env, policy, rec, min(horizon, s.resolve_steps), max_steps, event, first))
        return None

    def _progress_event(self, env: Env, rec: Recorder) -> Event:
        """The record of a resolution that the resolver's progress check started (a loop with no detector asked)."""
        rec.detection({})
        return self._event(env, rec, np.zeros(0, dtype=np.int64), Detection((), PROGRESS))

    def _event(self, env: Env, rec: Recorder, candidates: IntArray, det: Detection) -> Event:
        """The resolution's record. A resolver that planned some agents (joint search, LaCAM)
        says so in its optional ``start_notes()``: ``decided_by`` gets ``+joint`` / ``+lacam`` and
        the notes go to ``info["resolver"]``."""
        notes = dict(self.resolver.start_notes()) if hasattr(self.resolver, "start_notes") else {}
        planners = sorted({str(p) for p in notes.get("planned_by", ())})
        info = {**det.info, "resolver": notes} if notes else dict(det.info)
        return Event(env.step_count, rec.loops, tuple(candidates.tolist()), det.groups,
                     decided_by="+".join([det.decided_by, *planners]), info=info)

    def _accept(self, env: Env, policy: Policy, rec: Recorder, plan: ExecutionPlan) -> ExecutionPlan | None:
        """Execute the plan as recorded; with ``early_replan``, only up to the onset of a new stall, and
        with ``pace`` only up to the step before the reachable makespan grows (:func:`makespan_onset`).

        Returns the unexecuted remainder of a cut plan (the next roll-out starts with it).
        """
        s = self.settings
        onsets = () if env.done() else (stall_onset(plan, s.detection_window) if s.early_replan else None,
                                        makespan_onset(plan, s.detection_window) if s.pace else None)
        cut = min((c for c in onsets if c is not None), default=None)
        if cut is None:
            rec.extend(plan.positions[1:])
            return None
        env.restore(EnvSnapshot(plan.positions[cut].copy(), plan.start_step + cut))
        policy.set_state(plan.policy_states[cut])
        rec.extend(plan.positions[1 : cut + 1])
        return plan.suffix(cut)

    def _resolve(self, env: Env, policy: Policy, rec: Recorder, horizon: int, max_steps: int, event: Event,
                 first: FirstProbs | None = None) -> Event:
        """Strategized steps: ``horizon`` of them, longer while the resolver has a plan pending.

        ``first``: the policy's output at the current state, known from the look-ahead (its first
        step is not asked again; the policy's state is set to what that call left).
        """
        i = 0
        while (i < horizon or self.resolver.pending() > 0) and env.step_count < max_steps:
            if i >= horizon and plan_between(self.resolver, env):  # a long knot plan while the team falls behind,
                # or a shorter plan of everyone in place of the running one
                rec.event(replace(event, resolved_steps=i))
                event, horizon, i, first = self._progress_event(env, rec), 0, 0, None  # the look-ahead's output is stale
            nxt: IntArray | None
            if i == 0 and first is not None:
                policy.set_state(first.state_after)
                nxt = self.resolver.step(env, first.probs)
            else:
                nxt = fixed_step(self.resolver, env)  # a plan of everyone: the policy's output is not needed
                if nxt is None:
                    nxt = self.resolver.step(env, policy.action_probs(env))
                elif not skip_step(policy, env):
                    policy.action_probs(env)  # a policy without the skip hook is asked all the same (its state moves on)
            env.move_to(nxt)
            roles = self.resolver.roles()
            if i == 0:
                event = replace(event, roles=roles)
            rec.add(env.positions, role_codes(roles, env.num_agents))
            i += 1
            if env.done():
                break
        return replace(event, resolved_steps=i)


ROLE_CODE = {role: DECIDER_CODE[decider] for role, decider in ROLE_DECIDER.items()}
"""The decider code of each role (:data:`~llmdr.types.ROLE_DECIDER`)."""


def role_codes(roles: dict[int, Role], num_agents: int) -> npt.NDArray[np.int8]:
    """``(num_agents,)`` decider codes of one resolution step: each role's, the policy's for free agents."""
    codes = np.full(num_agents, DECIDER_CODE["policy"], dtype=np.int8)
    if roles:
        codes[list(roles)] = list(map(ROLE_CODE.__getitem__, roles.values()))
    return codes


def run_with(instance: Instance, config: RunConfig, method: Method, policy: Policy | None = None,
             record: dict[str, Any] | None = None) -> Episode:
    """Run one episode with objects that are already built.

    Args:
        instance: the problem.
        config: the settings; recorded with the trajectory as they were used (a resolver's
            own settings replace the config's, see :func:`recorded_config`).
        method: the method object (``method.name`` must equal ``config.method``).
        policy: the base policy (needed when ``method.uses_policy``); it gets ``config.seed``
            through its optional ``reseed`` hook (a seed fixed at construction wins), and its
            first output is checked (:class:`~llmdr.errors.PolicyError`).
        record: extra facts for ``result.extra`` (e.g. the policy's resolved spec).

    Returns:
        The episode's result and trajectory. ``result.wall_time`` is the whole episode, set-up (the
        environment, the policy's reset) included; ``result.extra["loop_time"]`` the step loop alone
        (``method.run``), the time its executed steps took.
    """
    if method.name != config.method:
        raise ValueError(f"method object {method.name!r} does not match config.method {config.method!r}")
    max_steps = config.max_steps or instance.max_steps
    warn_step_limit(instance, max_steps)
    t0 = time.perf_counter()
    env = make_env(instance, config.semantics)
    checked: Policy | None = None
    if method.uses_policy:
        if policy is None:
            raise ValueError(f"method {method.name!r} needs a policy")
        apply_seed(policy, config.seed)
        checked = CheckedPolicy(policy)
        checked.reset(instance)
    rec = Recorder(env.positions)
    t_loop = time.perf_counter()
    method.run(env, checked, rec, max_steps)
    loop = time.perf_counter() - t_loop
    extra = {**(record or {}), **rec.notes, "detector": rec.stats, "loop_time": loop}
    return _finish(instance, recorded_config(config, method), rec, time.perf_counter() - t0, extra)


def recorded_config(config: RunConfig, method: Method) -> RunConfig:
    """``config`` with what actually ran: the LLMDR method's resolver settings and detector spec."""
    if not isinstance(method, LlmdrMethod):
        return config
    settings = method.resolver.settings() if hasattr(method.resolver, "settings") else {}
    known = {k: v for k, v in settings.items() if k in ("block_cost", "escalate", "memory", "complete", "pace")}
    detector = str(getattr(method.detector, "spec", "") or getattr(method.detector, "name", "") or config.detector)
    return replace(config, detector=detector, **known)


def warn_step_limit(instance: Instance, max_steps: int) -> None:
    """Warn (``UserWarning``) when the makespan lower bound exceeds the step limit: the episode cannot succeed."""
    bound = lower_bound(instance)
    if bound > max_steps:
        warnings.warn(
            f"{instance.name}: the makespan lower bound {bound} exceeds max_steps {max_steps}; "
            "no method can succeed (raise --max-steps)",
            stacklevel=3,
        )


def _finish(instance: Instance, config: RunConfig, rec: Recorder, wall: float, extra: dict[str, Any]) -> Episode:
    paths, deciders = rec.paths(), rec.decider_codes()
    extra = {**extra, "decisions": decision_counts(paths, deciders, instance.goals)}
    events = [e.to_json() for e in rec.events]
    result = EpisodeResult.measure(instance.name, paths, instance.goals, lower_bound(instance), events, rec.loops,
                                   wall, extra)
    traj = Trajectory(
        instance=instance.name,
        grid=instance.grid.to_rows(),
        starts=instance.starts.tolist(),
        goals=instance.goals.tolist(),
        paths=paths.tolist(),
        success=result.success,
        steps=result.steps,
        max_steps=config.max_steps or instance.max_steps,
        config=config.to_dict(),
        result=result.to_dict(),
        events=events,
    )
    return Episode(result, traj, deciders)
