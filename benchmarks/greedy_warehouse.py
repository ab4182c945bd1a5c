"""Greedy alone vs greedy + LLMDR (rule engine) on paper100 warehouse 32 and 64 agents.

Every trajectory is validated. Run: ``python benchmarks/greedy_warehouse.py [--data DIR] [--limit N]``.
"""

from __future__ import annotations

import argparse
import time

from llmdr import RunConfig, load_instance_set, run_episode, validate_paths
from llmdr.instance import data_dir


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", default=None, help="benchmark data directory (default $LLMDR_DATA)")
    parser.add_argument("--limit", type=int, default=None, help="first N instances of each set")
    parser.add_argument("--policy", default="greedy")
    args = parser.parse_args()
    root = data_dir(args.data)
    print(f"{'set':<22} {'method':<16} {'SR':>6} {'EL':>8} {'LB':>8} {'seconds':>8}")
    for n in (32, 64):
        inst_set = load_instance_set(f"paper100/warehouse_{n}agents", data=root)
        instances = inst_set.instances[: args.limit]
        for method in ("base", "llmdr"):
            t0 = time.perf_counter()
            ok = steps = bound = 0
            for inst in instances:
                ep = run_episode(inst, RunConfig(method=method, policy=args.policy, detector="rules"))
                t = ep.trajectory
                validate_paths(inst.grid, inst.starts, inst.goals, t.paths, t.success, t.steps)
                ok += ep.result.success
                steps += ep.result.steps
                bound += ep.result.lower_bound
            k = len(instances)
            label = args.policy if method == "base" else f"{args.policy}+llmdr"
            print(f"{inst_set.name:<22} {label:<16} {100 * ok / k:>5.0f}% {steps / k:>8.2f} {bound / k:>8.2f} "
                  f"{time.perf_counter() - t0:>8.1f}")
    print("every trajectory passed the validator")


if __name__ == "__main__":
    main()
