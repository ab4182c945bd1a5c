"""Core speed: environment steps/s, PIBT step time, and one 64-agent warehouse LLMDR episode.

Run: ``python benchmarks/core_speed.py [--data DIR]`` (the warehouse map is generated when
the shared data is absent; it is identical to the shared file).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from llmdr import Env, RunConfig, random_instance, random_map, run_episode, warehouse_map
from llmdr.pibt import PibtPriorities, order_by_distance, pibt_step


def time_env(env: Env, steps: int, rng: np.random.Generator) -> float:
    """Steps per second with random joint actions."""
    actions = rng.integers(0, 5, size=(steps, env.num_agents))
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps / (time.perf_counter() - t0)


def time_pibt(env: Env, steps: int, rng: np.random.Generator) -> float:
    """Mean milliseconds per PIBT step (shortest-path preferences, dynamic priorities)."""
    prio = PibtPriorities(env.num_agents, 0)
    total = 0.0
    for _ in range(steps):
        dist_after = env.distances.after_actions(env.positions, env.neighbours)
        cand = order_by_distance(dist_after, rng)
        t0 = time.perf_counter()
        nxt = pibt_step(env.neighbours, env.flat_positions, prio.update(env.at_goal()), cand)
        total += time.perf_counter() - t0
        env.move_to(nxt)
    return 1000.0 * total / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=5, help="episodes per policy/method for the episode timing")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    maps = {"warehouse-10-20-10-2-1": warehouse_map(), "random-256-256-0.2": random_map(256, 256, 0.2, seed=0)}
    print(f"{'map':<24} {'agents':>6} {'env steps/s':>12} {'PIBT ms/step':>13}")
    for name, grid in maps.items():
        for n in (64, 256, 1024):
            inst = random_instance(grid, n, seed=1, max_steps=512)
            env = Env(inst)
            sps = time_env(env, args.steps, rng)
            ms = time_pibt(Env(inst, env.distances), max(20, args.steps // 4), rng)
            print(f"{name:<24} {n:>6} {sps:>12.0f} {ms:>13.3f}")
    print()
    for policy in ("greedy", "learned"):
        for method in ("base", "llmdr"):
            steps = wall = solved = 0.0
            for seed in range(args.episodes):
                inst = random_instance(maps["warehouse-10-20-10-2-1"], 64, seed=100 + seed, max_steps=512)
                t0 = time.perf_counter()
                r = run_episode(inst, RunConfig(method=method, policy=policy)).result
                wall += time.perf_counter() - t0
                steps += r.steps
                solved += r.success
            print(f"64-agent warehouse, {policy:<7} {method:<5}: {wall / args.episodes:.2f} s per episode, "
                  f"{steps / wall:.0f} executed steps/s, SR {100 * solved / args.episodes:.0f}% "
                  f"({args.episodes} generated instances)")


if __name__ == "__main__":
    main()
