"""Observation and lead-field speed: the NumPy / scipy twins against the compiled loops.

* ms per :meth:`llmdr.observations.ObservationBuilder.observe` call (the shipped model's nine channels,
  radius 4, with priorities) at 64, 256 and 1,024 agents on the warehouse map, over the positions of a
  random walk, ``LLMDR_OBS=python`` against the compiled windows (arrays checked bit for bit equal);
* ms per lead field (:class:`llmdr.strategies.LeadField`) over the real ones of LLMDR (rules)
  episodes, learned policy, on generated warehouse instances (the seeds of
  ``benchmarks/resolver_speed.py``), recorded while the episodes run and built again with
  ``LLMDR_LEAD=python`` (scipy's ``dijkstra``, cut to the A*'s cells) and compiled (the A* toward the
  lead on the cells it reaches; cells and values checked equal).

Each figure is the fastest of ``--repeats`` passes. Run:
``python benchmarks/obs_speed.py [--agents 64,256,1024] [--lead-agents 256] [--instances 1] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any
from unittest import mock

import numpy as np

from llmdr import Env, RunConfig, native, random_instance, run_episode, warehouse_map
from llmdr.observations import ObservationBuilder, ObservationSpec
from llmdr.strategies import CellGraph, LeadField

SHIPPED = ("agents", "obstacles", "heuristic_up", "heuristic_down", "heuristic_left", "heuristic_right",
           "distance", "at_goal", "priority")


def walk(agents: int, steps: int) -> tuple[Env, list[np.ndarray]]:
    """A generated warehouse instance and its positions over ``steps`` random joint actions."""
    env = Env(random_instance(warehouse_map(), agents, seed=1, max_steps=steps + 1))
    rng = np.random.default_rng(0)
    out = []
    for _ in range(steps):
        out.append(env.positions.copy())
        env.step(rng.integers(0, 5, size=agents))
    return env, out


def observe_ms(builder: ObservationBuilder, steps: list[np.ndarray], impl: str, repeats: int) -> tuple[float, list[Any]]:
    """Mean ms per ``observe`` call (fastest pass) with ``LLMDR_OBS=impl``, and the arrays of one pass."""
    os.environ["LLMDR_OBS"] = impl
    prio = np.linspace(1.0, 0.0, builder.num_agents)
    best, arrays = np.inf, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        arrays = [builder.observe(pos, prio) for pos in steps]
        best = min(best, time.perf_counter() - t0)
    os.environ.pop("LLMDR_OBS")
    return 1e3 * best / len(steps), arrays


def record_fields(agents: int, instances: int) -> list[tuple[CellGraph, int, np.ndarray, float, int]]:
    """The lead fields of LLMDR (rules) episodes: ``(graph, goal, blocked, block_cost, anchor)`` of each."""
    calls: list[tuple[CellGraph, int, np.ndarray, float, int]] = []
    original = LeadField.__init__

    def recording(field: LeadField, graph: CellGraph, goal: int, blocked: np.ndarray, block_cost: float, anchor: int) -> None:
        calls.append((graph, int(goal), np.array(blocked), float(block_cost), int(anchor)))
        original(field, graph, goal, blocked, block_cost, anchor)

    with mock.patch.object(LeadField, "__init__", recording):
        for i in range(instances):
            inst = random_instance(warehouse_map(), agents, seed=1000 + i)
            run_episode(inst, RunConfig(method="llmdr", policy="learned", detector="rules", seed=i))
    return calls


def fields_ms(calls: list[tuple[CellGraph, int, np.ndarray, float, int]], impl: str, repeats: int) -> tuple[float, list[Any]]:
    """Mean ms per field (fastest pass) with ``LLMDR_LEAD=impl``, and the fields (cells and values) of one pass."""
    os.environ["LLMDR_LEAD"] = impl
    best, fields = np.inf, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        built = [LeadField(*call) for call in calls]
        best = min(best, time.perf_counter() - t0)
        fields = [np.concatenate([f.cells.astype(np.float64), f.values]) for f in built]
    os.environ.pop("LLMDR_LEAD")
    return 1e3 * best / max(len(calls), 1), fields


def same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    """Bit-for-bit equality of two lists of arrays."""
    return len(a) == len(b) and all(x.tobytes() == y.tobytes() for x, y in zip(a, b))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", default="64,256,1024", help="warehouse sizes for observe (default 64,256,1024)")
    parser.add_argument("--steps", type=int, default=30, help="observe calls per pass (default 30)")
    parser.add_argument("--lead-agents", default="256", help="warehouse sizes of the recorded episodes (default 256)")
    parser.add_argument("--instances", type=int, default=1, help="episodes per lead-field size (default 1)")
    parser.add_argument("--repeats", type=int, default=3, help="passes; the fastest counts (default 3)")
    args = parser.parse_args()
    if native.MODULE is None:
        raise SystemExit("llmdr._lacam is not built (pip install -e . builds it): nothing to compare")
    print("ObservationBuilder.observe, shipped model's 9 channels, radius 4, warehouse; ms per call")
    print(f"{'agents':>6} {'NumPy ms':>9} {'compiled ms':>11} {'speed-up':>8} {'same':>5}")
    for agents in (int(a) for a in args.agents.split(",")):
        env, steps = walk(agents, args.steps)
        builder = ObservationBuilder(ObservationSpec(4, SHIPPED))
        builder.reset(env.grid, env.goals)
        slow, slow_out = observe_ms(builder, steps, "python", args.repeats)
        fast, fast_out = observe_ms(builder, steps, "compiled", args.repeats)
        print(f"{agents:>6} {slow:>9.3f} {fast:>11.3f} {slow / fast:>7.1f}x {'yes' if same(slow_out, fast_out) else 'NO':>5}",
              flush=True)
    print("\nlead fields of LLMDR (rules) episodes, learned policy, warehouse; ms per field")
    print(f"{'agents':>6} {'fields':>6} {'scipy ms':>9} {'compiled ms':>11} {'speed-up':>8} {'same':>5}")
    for agents in (int(a) for a in args.lead_agents.split(",")):
        calls = record_fields(agents, args.instances)
        slow, slow_out = fields_ms(calls, "python", args.repeats)
        fast, fast_out = fields_ms(calls, "compiled", args.repeats)
        print(f"{agents:>6} {len(calls):>6} {slow:>9.3f} {fast:>11.3f} {slow / max(fast, 1e-9):>7.1f}x "
              f"{'yes' if same(slow_out, fast_out) else 'NO':>5}", flush=True)


if __name__ == "__main__":
    main()
