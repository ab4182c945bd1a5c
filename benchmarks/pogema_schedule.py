"""LaCAM's plans under POGEMA's priority rule: the plan's length and the schedule's, per instance set.

Under ``semantics="pogema"`` an agent may only follow a lower-indexed one into the cell it leaves. LaCAM then
plans with no rotation (``rotations=False``) and :meth:`llmdr.env.PogemaEnv.schedule` runs the plan with waits
where the rule needs them. This script plans generated instances both ways and prints, per set: LaCAM's SR, the
mean makespan of the plain plan (``rotations=True``, the paper's rules), of the plan with no rotation, and of its
schedule under POGEMA's rules; the share of plain plans the rule cannot run at all (a rotation); and how many
schedules, replayed through ``PogemaEnv.move_to``, had a move changed (always 0). No pogema install needed.

    python benchmarks/pogema_schedule.py --instances 10
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from llmdr import random_instance, random_map, warehouse_map
from llmdr.env import PogemaEnv
from llmdr.grid import Grid
from llmdr.lacam import solve

SETS = (("random32", 64), ("random32", 128), ("warehouse", 64), ("warehouse", 192))


def grid_of(kind: str) -> Grid:
    return warehouse_map() if kind == "warehouse" else random_map(32, 32, 0.2, seed=3)


def replay_changes(env: PogemaEnv, steps: np.ndarray) -> int:
    """Moves ``PogemaEnv.move_to`` changed when replaying the schedule's rows (0: it ran as scheduled)."""
    for row in steps[1:]:
        env.move_to(row)
    return env.changed_moves


def measure(kind: str, agents: int, instances: int, time_limit: float) -> dict[str, float]:
    grid = grid_of(kind)
    plain, free, scheduled, stuck, changed, solved = [], [], [], 0, 0, 0
    for seed in range(instances):
        inst = random_instance(grid, agents, seed=seed)
        env = PogemaEnv(inst)
        team = np.arange(agents)
        rows = env.distances.rows()
        base = solve(env.neighbours, env.flat_positions, env.goal_flat, rows, time_limit=time_limit, seed=seed)
        found = solve(env.neighbours, env.flat_positions, env.goal_flat, rows, time_limit=time_limit, seed=seed,
                      rotations=False)
        if base.plan is not None:
            plain.append(len(base.plan) - 1)
            stuck += env.schedule(team, base.plan) is None
        if found.plan is None:
            continue
        steps = env.schedule(team, found.plan)
        if steps is None:
            continue
        solved += 1
        free.append(len(found.plan) - 1)
        scheduled.append(len(steps) - 1)
        changed += replay_changes(PogemaEnv(inst), steps)
    mean = lambda xs: statistics.mean(xs) if xs else float("nan")  # noqa: E731
    return {"sr": 100.0 * solved / instances, "plain": mean(plain), "free": mean(free), "scheduled": mean(scheduled),
            "stuck": 100.0 * stuck / max(1, len(plain)), "changed": changed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--instances", type=int, default=10, help="generated instances per set (default 10)")
    parser.add_argument("--time", type=float, default=5.0, help="LaCAM's seconds per plan (default 5)")
    args = parser.parse_args()
    print(f"{'map':<10} {'agents':>6} {'SR':>5} {'plain mksp':>10} {'no-rotation mksp':>16} {'scheduled mksp':>14} "
          f"{'plain not runnable':>18} {'moves changed':>13}")
    for kind, agents in SETS:
        r = measure(kind, agents, args.instances, args.time)
        print(f"{kind:<10} {agents:>6} {r['sr']:>4.0f}% {r['plain']:>10.1f} {r['free']:>16.1f} {r['scheduled']:>14.1f} "
              f"{r['stuck']:>17.0f}% {r['changed']:>13d}", flush=True)


if __name__ == "__main__":
    main()
