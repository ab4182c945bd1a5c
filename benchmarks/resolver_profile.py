"""Where LLMDR's step goes: ms per executed step of each part of the loop, policy and resolver.

``resolver_speed.py`` times LLMDR's step loop as a whole against the base policy's. This script splits
the same episodes (the same generated instances, seeds and validation) into parts: the policy's calls,
the resolver's step, its planners (joint search, LaCAM on a knot, LaCAM for everyone), the lead fields,
the rule detector, the environment's moves, the recording. Each part is timed by a wrapper around one
function or method, and counts its own time: a part called inside another is taken out of the outer
one, so the figures add up to the step loop's time (``unattributed``: the loop's own lines and what
no wrapper covers). The wrappers cost about a microsecond per call, so the total runs a little above
``resolver_speed.py``'s figure; compare parts within one run.

Run: ``python benchmarks/resolver_profile.py [--instances 5] [--size warehouse:256]``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import resolver_speed  # benchmarks/ is the script's folder

from llmdr import env as env_module
from llmdr import make_policy, random_instance, recording, runner, strategies

PARTS: tuple[tuple[Any, str, str], ...] = (
    (strategies.StrategizedPibt, "step", "resolver step"),
    (strategies.StrategizedPibt, "start", "resolution start"),
    (strategies.StrategizedPibt, "plan_between", "progress check"),
    (strategies.StrategizedPibt, "fixed_step", "plan-of-everyone step"),
    (strategies.StrategizedPibt, "_assign_roles", "roles"),
    (strategies.StrategizedPibt, "_pace", "pace"),
    (strategies.StrategizedPibt, "_lead_field", "lead fields"),
    (strategies.StrategizedPibt, "_plan_joint", "joint search"),
    (strategies.StrategizedPibt, "_plan_lacam", "LaCAM knots"),
    (strategies.StrategizedPibt, "_plan_everyone", "LaCAM for everyone"),
    (strategies.StrategizedPibt, "_refine", "LaCAM refinement"),
    (runner, "rollout", "look-ahead (its own work)"),
    (runner, "build_window", "detection window"),
    (runner, "role_codes", "role codes"),
    (runner.LlmdrMethod, "_accept", "accepting a plan"),
    (env_module.Env, "move_to", "env.move_to"),
    (env_module.Env, "step", "env.step"),
    (recording.Recorder, "add", "recording"),
)
"""The timed parts: (owner, attribute, label)."""


class Timers:
    """Self time and calls per label; a part timed inside another is taken out of the outer one."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        self.calls: Counter[str] = Counter()
        self._inner: list[float] = []

    def wrap(self, label: str, func: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            self._inner.append(0.0)
            try:
                return func(*args, **kwargs)
            finally:
                spent = time.perf_counter() - start
                inner = self._inner.pop()
                self.seconds[label] += spent - inner
                self.calls[label] += 1
                if self._inner:
                    self._inner[-1] += spent
        return timed

    def clear(self) -> None:
        self.seconds.clear()
        self.calls.clear()


@contextmanager
def timed_parts(timers: Timers, parts: tuple[tuple[Any, str, str], ...]) -> Iterator[None]:
    """Every part wrapped while the block runs; the originals put back after it."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in parts]
    try:
        for (owner, name, original), (_, _, label) in zip(saved, parts):
            setattr(owner, name, timers.wrap(label, original))
        yield
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)


def profile(kind: str, agents: int, instances: int, policy_spec: str = "learned") -> tuple[float, int, Timers]:
    """LLMDR (rules) on ``instances`` generated instances of one size (resolver_speed's): the step loop's seconds,
    the executed steps and the parts' timers."""
    grid = resolver_speed.make_grid(kind)
    policy = make_policy(policy_spec)
    timers = Timers()
    parts = ((type(policy), "action_probs", "policy"), *PARTS)
    resolver_speed.timed_episode(random_instance(grid, agents, seed=999), "base", policy, seed=0, max_steps=8)
    total, steps = 0.0, 0
    with timed_parts(timers, parts):
        for i in range(instances):
            timing = resolver_speed.timed_episode(random_instance(grid, agents, seed=1000 + i), "llmdr", policy, seed=i)
            total += timing.seconds
            steps += timing.steps
    return total, steps, timers


def report(total: float, steps: int, timers: Timers) -> str:
    """The parts, dearest first, in ms per executed step, and the unattributed rest."""
    per = 1e3 / max(steps, 1)
    lines = [f"LLMDR (rules) step loop: {total * per:.3f} ms per executed step over {steps} steps",
             f"{'part':<28} {'ms/step':>8} {'calls':>7}"]
    for label, seconds in sorted(timers.seconds.items(), key=lambda item: -item[1]):
        lines.append(f"{label:<28} {seconds * per:>8.3f} {timers.calls[label]:>7}")
    lines.append(f"{'unattributed':<28} {(total - sum(timers.seconds.values())) * per:>8.3f}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instances", type=int, default=5, help="generated instances (default 5)")
    parser.add_argument("--size", default="warehouse:256", help="MAP:AGENTS, MAP warehouse or random256 (default warehouse:256)")
    parser.add_argument("--policy", default="learned", help="base policy spec (default: the shipped model)")
    args = parser.parse_args()
    (kind, agents), = resolver_speed.parse_sizes(args.size)
    print(report(*profile(kind, agents, args.instances, args.policy)))


if __name__ == "__main__":
    main()
