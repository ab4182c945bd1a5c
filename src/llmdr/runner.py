"""Episode runners: the policy alone, PIBT-shielded, plain PIBT, and the LLMDR loop (Section IV).

The LLMDR loop, repeated until success or ``max_steps``:

1. from a snapshot, roll the base policy forward ``plan_length`` steps (the plan);
2. candidates: agents off their goal during the plan and agents in the 9x9 square
   around one of them; the window is the plan's first ``detection_window`` steps;
3. the detector returns deadlock groups;
4. no group: the plan stands as executed (with ``early_replan``, our extension, only up
   to the step at which an agent newly stalls, so the next window sees the stall at
   once; the plan beyond the window is then simulated only when the window shows no
   deadlock, so candidates come from the window's steps); otherwise roll back and run
   ``plan_length`` steps of strategized PIBT
   (``resolve_steps``, our extension, caps that; default 4), re-deriving roles and
   moves every step.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from llmdr.detection import DeadlockDetector, Detection, ExecutionPlan, build_window, stall_onset
from llmdr.env import Env, EnvSnapshot
from llmdr.factory import make_detector, make_policy, policy_record
from llmdr.instance import Instance, lower_bound
from llmdr.pibt import PibtPriorities, order_by_distance, pibt_step
from llmdr.policies import CheckedPolicy, Policy, apply_seed, greedy_actions
from llmdr.results import EpisodeResult, RunConfig, Trajectory
from llmdr.strategies import Resolver, StrategizedPibt
from llmdr.types import IntArray


@dataclass
class Episode:
    """A finished episode: its metrics and its full trajectory."""

    result: EpisodeResult
    trajectory: Trajectory


class _Recorder:
    """Collects positions step by step; nothing is copied beyond one array per step."""

    def __init__(self, env: Env) -> None:
        self.frames: list[IntArray] = [env.positions.copy()]

    def add(self, positions: IntArray) -> None:
        self.frames.append(positions.copy())

    def extend(self, frames: IntArray) -> None:
        self.frames.extend(np.asarray(frames))

    def paths(self) -> IntArray:
        """``(num_agents, T + 1, 2)``."""
        return np.stack(self.frames, axis=1)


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
    while len(actions) < steps and not at_goal[-1].all():
        act = greedy_actions(policy.action_probs(env))
        env.step(act)
        actions.append(act)
        positions.append(env.positions.copy())
        at_goal.append(env.at_goal())
        dist.append(env.distances.of(env.positions))
        states.append(policy.get_state())
    n = env.num_agents
    return ExecutionPlan(
        start,
        np.stack(positions),
        np.stack(actions) if actions else np.zeros((0, n), dtype=np.int64),
        np.stack(at_goal),
        np.stack(dist),
        tuple(states),
    )


def _keep_plan(env: Env, policy: Policy, rec: _Recorder, plan: ExecutionPlan, config: RunConfig) -> ExecutionPlan | None:
    """Execute the plan as recorded; with ``early_replan``, only up to the onset of a new stall.

    Returns the unexecuted remainder of a cut plan (the next roll-out starts with it).
    """
    cut = stall_onset(plan, config.detection_window) if config.early_replan else None
    if cut is None:
        rec.extend(plan.positions[1:])
        return None
    env.restore(EnvSnapshot(plan.positions[cut].copy(), plan.start_step + cut))
    policy.set_state(plan.policy_states[cut])
    rec.extend(plan.positions[1 : cut + 1])
    return plan.suffix(cut)


def _shielded_step(env: Env, candidates: IntArray, priorities: PibtPriorities) -> None:
    prio = priorities.update(env.at_goal())
    env.move_to(pibt_step(env.neighbours, env.flat_positions, prio, candidates))


def _run_stepwise(env: Env, rec: _Recorder, policy: Policy | None, config: RunConfig, max_steps: int) -> None:
    """The base, shield and pibt methods: one decision per step."""
    priorities = PibtPriorities(env.num_agents, config.seed)
    rng = np.random.default_rng(config.seed)
    while env.step_count < max_steps and not env.done():
        if config.method == "pibt":
            dist_after = env.distances.after_actions(env.positions, env.neighbours)
            _shielded_step(env, order_by_distance(dist_after, rng), priorities)
        else:
            assert policy is not None
            probs = policy.action_probs(env)
            if config.method == "shield":
                _shielded_step(env, np.argsort(-probs, axis=1, kind="stable"), priorities)
            else:
                env.step(greedy_actions(probs))
        rec.add(env.positions)


def _roles_json(resolver: Resolver) -> dict[str, str]:
    return {str(a): r.value for a, r in sorted(resolver.roles().items())}


def _event(env: Env, loop: int, window_ids: IntArray, det: Detection) -> dict[str, Any]:
    """A resolution's record; its roles are filled in at its first step."""
    return {
        "step": env.step_count,
        "loop": loop,
        "candidates": window_ids.tolist(),
        "groups": [g.to_json() for g in det.groups],
        "roles": {},
        "decided_by": det.decided_by,
        "resolved_steps": 0,
        "info": dict(det.info),
    }


def _resolve(
    env: Env, rec: _Recorder, policy: Policy, resolver: Resolver, horizon: int, max_steps: int, event: dict[str, Any],
) -> None:
    """Strategized steps: ``horizon`` of them, longer while the resolver has a plan pending."""
    i = 0
    while (i < horizon or resolver.pending() > 0) and env.step_count < max_steps:
        probs = policy.action_probs(env)
        env.move_to(resolver.step(env, probs))
        if i == 0:
            event["roles"] = _roles_json(resolver)
        rec.add(env.positions)
        i += 1
        event["resolved_steps"] = i
        if env.done():
            return


def _run_llmdr(
    env: Env, rec: _Recorder, policy: Policy, detector: DeadlockDetector, resolver: Resolver,
    config: RunConfig, max_steps: int, events: list[dict[str, Any]], stats: dict[str, float],
) -> int:
    """The LLMDR loop; returns the number of detection loops. Numeric ``Detection.info``
    entries are summed into ``stats``."""
    loops = 0
    carry: ExecutionPlan | None = None
    while env.step_count < max_steps and not env.done():
        snap, hidden = env.snapshot(), policy.get_state()
        horizon = min(config.plan_length, max_steps - env.step_count)
        # with early_replan the plan beyond the window is only simulated if it will be executed
        first = min(config.detection_window, horizon) if config.early_replan else horizon
        plan, carry = rollout(env, policy, first, carry), None
        loops += 1
        if env.done():
            rec.extend(plan.positions[1:])
            break
        window = build_window(plan, env.goals, config.detection_window)
        det = detector.detect(window) if window.num_candidates else Detection((), detector.name)
        _accumulate(stats, det.info)
        if not det.groups:
            plan = rollout(env, policy, horizon, plan)
            if env.done():
                rec.extend(plan.positions[1:])
                break
            carry = _keep_plan(env, policy, rec, plan, config)
            continue
        env.restore(snap)
        policy.set_state(hidden)
        resolver.start(env, det.groups)
        event = _event(env, loops, window.agent_ids, det)
        events.append(event)
        _resolve(env, rec, policy, resolver, min(horizon, config.resolution_length), max_steps, event)
    return loops


def _accumulate(stats: dict[str, float], info: Any) -> None:
    for key, value in info.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            stats[key] = stats.get(key, 0) + value


def run_episode(
    instance: Instance,
    config: RunConfig | None = None,
    policy: Policy | None = None,
    detector: DeadlockDetector | None = None,
    resolver: Resolver | None = None,
) -> Episode:
    """Run one episode with ``config.method``.

    Args:
        instance: the problem.
        config: the settings (default :class:`RunConfig`).
        policy: the base policy; built from ``config.policy`` when ``None``. Either way it
            gets ``config.seed`` through its optional ``reseed`` hook (a seed fixed at
            construction wins), and its first output is checked (:class:`PolicyError`).
        detector: the deadlock detector; built from ``config.detector`` when ``None``.
        resolver: the resolution strategy (default :class:`StrategizedPibt` seeded with
            ``config.seed``; a resolver passed in gets its ``reseed`` hook called when it has one).

    Returns:
        The episode's result and trajectory.
    """
    config = config or RunConfig()
    max_steps = config.max_steps or instance.max_steps
    warn_step_limit(instance, max_steps)
    t0 = time.perf_counter()
    env = Env(instance)
    extra: dict[str, Any] = {}
    checked: Policy | None = None
    if config.method != "pibt":
        policy = policy or make_policy(config.policy, seed=config.seed)
        apply_seed(policy, config.seed)
        extra["policy"] = policy_record(config.policy, policy)
        checked = CheckedPolicy(policy)
        checked.reset(instance)
    rec = _Recorder(env)
    events: list[dict[str, Any]] = []
    loops = 0
    stats: dict[str, float] = {}
    if config.method == "llmdr":
        assert checked is not None
        detector = detector or make_detector(config.detector)
        chosen: Resolver = resolver or StrategizedPibt(seed=config.seed)
        apply_seed(chosen, config.seed)
        loops = _run_llmdr(env, rec, checked, detector, chosen, config, max_steps, events, stats)
    else:
        _run_stepwise(env, rec, checked, config, max_steps)
    extra["detector"] = stats
    return _finish(instance, config, env, rec, events, loops, time.perf_counter() - t0, extra)


def warn_step_limit(instance: Instance, max_steps: int) -> None:
    """Warn (``UserWarning``) when the makespan lower bound exceeds the step limit: the episode cannot succeed."""
    bound = lower_bound(instance)
    if bound > max_steps:
        warnings.warn(
            f"{instance.name}: the makespan lower bound {bound} exceeds max_steps {max_steps}; "
            "no method can succeed (raise --max-steps)",
            stacklevel=3,
        )


def _finish(
    instance: Instance, config: RunConfig, env: Env, rec: _Recorder,
    events: list[dict[str, Any]], loops: int, wall: float, extra: dict[str, Any],
) -> Episode:
    paths = rec.paths()
    result = EpisodeResult.measure(instance.name, paths, instance.goals, lower_bound(instance), events, loops, wall, extra)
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
    return Episode(result, traj)
