"""A knot's cost against the map's size: ``make_knot`` and its LaCAM plan on random maps of growing side.

Issue 12 asks for resolver costs proportional to the deadlocked agents, not to the map: a knot is cut out
as a MAPF problem on the box around its seeds (:mod:`llmdr.knots`), so its cost should stay flat as the map
grows. For each side, 64 agents are placed at random (seed 0) with their distance fields computed (an
episode has them), the knot is agent 0 and the agent nearest it (limit 6, the resolver's radius 3, path 8
and 150 cells), and the script prints the mean ms of ``make_knot`` and of LaCAM on the knot's problem over
``--repeats`` calls, the region's and the box's cells, and the knot's distance table in KiB.

    python benchmarks/knot_speed.py [--sides 64,512,2048] [--repeats 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from llmdr import random_instance, random_map
from llmdr.env import Env
from llmdr.knots import make_knot
from llmdr.lacam import solve
from llmdr.strategies import KNOT_CELLS, KNOT_LIMIT, KNOT_PATH, KNOT_RADIUS, LACAM_NODES


def measure(side: int, repeats: int) -> dict[str, float]:
    env = Env(random_instance(random_map(side, side, 0.2, seed=0), 64, seed=0))
    env.distances.of(env.positions)  # the fields an episode has anyway
    gap = np.abs(env.positions - env.positions[0]).sum(axis=1)
    gap[0] = np.iinfo(gap.dtype).max
    core = [0, int(np.argmin(gap))]

    def cut():
        return make_knot(env, core, KNOT_LIMIT, radius=KNOT_RADIUS, path_length=KNOT_PATH, max_cells=KNOT_CELLS)

    knot = cut()
    if knot is None:
        raise SystemExit(f"side {side}: the knot has no local goals")
    t0 = time.perf_counter()
    for _ in range(repeats):
        knot = cut()
    t1 = time.perf_counter()
    assert knot is not None
    for _ in range(repeats):
        solve(knot.box.table, knot.starts, knot.goals, knot.dist, time_limit=2.0, node_limit=LACAM_NODES,
              blocked=knot.blocked.astype(np.int64))
    t2 = time.perf_counter()
    return {"knot_ms": 1e3 * (t1 - t0) / repeats, "lacam_ms": 1e3 * (t2 - t1) / repeats, "region": len(knot.cells),
            "box": len(knot.box.cells), "kib": knot.dist.nbytes / 1024}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sides", default="64,512,2048", help="map sides (default 64,512,2048)")
    parser.add_argument("--repeats", type=int, default=20, help="calls timed per side (default 20)")
    args = parser.parse_args()
    print(f"{'side':>5} {'make_knot ms':>12} {'LaCAM ms':>8} {'region':>6} {'box':>5} {'dist KiB':>8}")
    for side in (int(s) for s in args.sides.split(",")):
        r = measure(side, args.repeats)
        print(f"{side:>5} {r['knot_ms']:>12.2f} {r['lacam_ms']:>8.2f} {r['region']:>6} {r['box']:>5} {r['kib']:>8.1f}",
              flush=True)


if __name__ == "__main__":
    main()
