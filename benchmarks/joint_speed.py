"""Joint search speed: ms per ``joint_plan`` call, the NumPy search against the compiled one.

The knots are the real ones of LLMDR (rules) episodes: the generated warehouse instances of
``benchmarks/resolver_speed.py`` (same seeds, the learned policy), each call to
:func:`llmdr.joint.joint_plan` recorded with the environment's state at that moment (the
resolver's own module attribute is wrapped while the episodes run). Every recorded knot is then
planned again with ``LLMDR_JOINT=python`` and with the compiled search, each with a generator of
the same seed; the script checks that both give the same plan and leave the generator in the same
state, and prints the mean ms per call (best of ``--repeats`` passes over the knots).

Run: ``python benchmarks/joint_speed.py [--instances 3] [--agents 64,256,512] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from unittest import mock

import numpy as np

import llmdr.strategies
from llmdr import Env, RunConfig, native, random_instance, run_episode, warehouse_map
from llmdr.env import EnvSnapshot
from llmdr.joint import joint_plan


@dataclass(frozen=True)
class Knot:
    """One recorded call: the environment's state and the knot's agents."""

    env: Env
    snapshot: EnvSnapshot
    agents: list[int]


def record_knots(agents: int, instances: int) -> list[Knot]:
    """The joint searches of LLMDR (rules) episodes on ``instances`` generated warehouse instances."""
    knots: list[Knot] = []

    def recording(env: Env, knot: Sequence[int], **kwargs: Any) -> Any:
        copy = Env(env.instance, env.distances)
        knots.append(Knot(copy, env.snapshot(), list(knot)))
        return joint_plan(env, knot, **kwargs)

    with mock.patch.object(llmdr.strategies, "joint_plan", recording):
        for i in range(instances):
            inst = random_instance(warehouse_map(), agents, seed=1000 + i)
            run_episode(inst, RunConfig(method="llmdr", policy="learned", detector="rules", seed=i))
    return knots


def plan_all(knots: list[Knot], impl: str) -> tuple[float, list[Any]]:
    """Seconds for one pass of ``joint_plan`` over ``knots`` with ``LLMDR_JOINT=impl``, and each
    call's plan with the next draw of its generator."""
    os.environ["LLMDR_JOINT"] = impl
    seconds, outcomes = 0.0, []
    for k, knot in enumerate(knots):
        knot.env.restore(knot.snapshot)
        rng = np.random.default_rng(k)
        t0 = time.perf_counter()
        plan = joint_plan(knot.env, knot.agents, rng=rng)
        seconds += time.perf_counter() - t0
        outcomes.append((None if plan is None else plan.tolist(), int(rng.integers(2**62))))
    return seconds, outcomes


def best_ms(knots: list[Knot], impl: str, repeats: int) -> tuple[float, list[Any]]:
    """The mean ms per call of the fastest of ``repeats`` passes, and the outcomes."""
    runs = [plan_all(knots, impl) for _ in range(repeats)]
    return 1e3 * min(s for s, _ in runs) / max(len(knots), 1), runs[0][1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instances", type=int, default=3, help="generated instances per size (default 3)")
    parser.add_argument("--agents", default="64,256,512", help="warehouse sizes (default 64,256,512)")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the knots; the fastest counts")
    args = parser.parse_args()
    if native.MODULE is None:
        raise SystemExit("llmdr._lacam is not built (pip install -e . builds it): nothing to compare")
    print("knots of LLMDR (rules) episodes, learned policy, generated warehouse instances; ms per joint_plan call")
    print(f"{'agents':>6} {'knots':>6} {'2-agent':>7} {'NumPy ms':>9} {'compiled ms':>11} {'speed-up':>8} {'same':>5}")
    for agents in (int(a) for a in args.agents.split(",")):
        knots = record_knots(agents, args.instances)
        slow, slow_out = best_ms(knots, "python", args.repeats)
        fast, fast_out = best_ms(knots, "compiled", args.repeats)
        pairs = sum(len(k.agents) == 2 for k in knots)
        print(f"{agents:>6} {len(knots):>6} {pairs:>7} {slow:>9.2f} {fast:>11.2f} {slow / fast:>7.1f}x "
              f"{'yes' if slow_out == fast_out else 'NO':>5}", flush=True)
    os.environ.pop("LLMDR_JOINT")


if __name__ == "__main__":
    main()
