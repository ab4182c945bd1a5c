"""Set-up speed (issue 12): loading instance sets, set-up at scale, csgraph BFS against the old numpy BFS.

Prints three tables, each figure labelled with what it is and its target:

1. ``load``: seconds to load each paper100 set with ``llmdr.load_instance_set`` (validation
   included), empty cache first. Target: ``paper100/warehouse_64agents`` <= 0.5 s.
2. ``set-up``: seconds and peak memory of one instance's set-up, each in a fresh process:
   ``make_instance`` (validation and the lower bound behind the default step limit) +
   ``Env(instance)`` + the first lookups of an episode (``distances.of`` and
   ``distances.after_actions`` for every agent). Peak memory is the process's peak
   resident set (``VmHWM``), interpreter, libraries and the map included; the peak before
   the set-up (after the imports and the map) is printed next to it. The agents are drawn beforehand with
   ``llmdr.generators.random_instance`` (its time is printed too, not part of the set-up).
   Targets: 1,024 agents on a generated 256x256 random map <= 2 s; 64 agents on
   2048x2048: <= 10 s and <= 1 GB.
3. ``BFS``: 64 distance fields on the warehouse and the 256x256 map, the csgraph
   breadth-first search of :mod:`llmdr.distances` against the hand-written numpy BFS it
   replaced (kept below as the baseline); the fields must be identical.

Run: ``python benchmarks/setup_speed.py [--data DIR] [--sets all] [--skip-big]``
(``--data`` defaults to ``$LLMDR_DATA``; without data the load table is skipped).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from llmdr import Env, load_instance_set, make_instance, random_instance, random_map, warehouse_map
from llmdr.distances import UNREACHABLE, DistanceTable, clear_distance_cache, grid_graph, neighbour_table
from llmdr.grid import Grid
from llmdr.types import Coord

LOAD_TARGET_S = 0.5
SETUPS = [  # (map side, agents, seconds target, MB target)
    (256, 1024, 2.0, None),
    (2048, 64, 10.0, 1024.0),
]
DENSITY = 0.2


def old_bfs_batch(grid: Grid, goals: Sequence[Coord]) -> np.ndarray:
    """The numpy BFS that llmdr used before csgraph (verbatim): all goals expanded level by level together."""
    h, w = grid.shape
    n_cells = h * w
    nbr = neighbour_table(grid)[:, 1:]
    dist = np.full((len(goals), n_cells), UNREACHABLE, dtype=np.int32)
    g_idx = np.arange(len(goals), dtype=np.int64)
    cells = np.array([r * w + c for r, c in goals], dtype=np.int64)
    free = ~grid.obstacles.reshape(-1)
    keep = free[cells]
    g_idx, cells = g_idx[keep], cells[keep]
    dist[g_idx, cells] = 0
    level = 0
    while cells.size:
        level += 1
        cand = nbr[cells].reshape(-1)
        gg = np.repeat(g_idx, 4)
        ok = cand >= 0
        cand, gg = cand[ok], gg[ok]
        fresh = dist[gg, cand] == UNREACHABLE
        key = np.unique(gg[fresh] * n_cells + cand[fresh])
        g_idx, cells = np.divmod(key, n_cells)
        dist[g_idx, cells] = level
    return dist.reshape(len(goals), h, w)


def verdict(value: float, target: float | None) -> str:
    return "-" if target is None else ("met" if value <= target else "MISSED")


def load_table(data: Path, sets: list[str]) -> None:
    """Seconds to load (and validate) each set, with an empty distance cache."""
    print(f"{'load: set':<36} {'instances':>9} {'seconds':>8} {'target':>8} {'':>6}")
    for spec in sets:
        clear_distance_cache()
        t0 = time.perf_counter()
        loaded = load_instance_set(spec, data)
        secs = time.perf_counter() - t0
        target = LOAD_TARGET_S if spec.endswith("warehouse_64agents") else None
        shown = f"<= {target}" if target is not None else "-"
        print(f"{spec:<36} {len(loaded):>9} {secs:>8.3f} {shown:>8} {verdict(secs, target):>6}")


def peak_rss_mb() -> float:
    """This process's peak resident set in MB: ``VmHWM`` (reset by exec, unlike ``ru_maxrss``), else ``getrusage``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def setup_child(side: int, cells_file: str) -> dict[str, float]:
    """The measured set-up, run in a fresh process: make_instance + Env + the first lookups."""
    grid = random_map(side, side, DENSITY, seed=0)
    cells = np.load(cells_file)
    base_rss = peak_rss_mb()
    t0 = time.perf_counter()
    inst = make_instance(grid, cells["starts"], cells["goals"], name=f"{grid.name}:{len(cells['starts'])}a")
    t1 = time.perf_counter()
    env = Env(inst)
    env.distances.of(env.positions)
    env.distances.after_actions(env.positions, env.neighbours)
    t2 = time.perf_counter()
    peak = peak_rss_mb()
    return {"make": t1 - t0, "env": t2 - t1, "total": t2 - t0, "peak_mb": peak, "base_mb": base_rss,
            "max_steps": inst.max_steps, "table_mb": env.distances.nbytes / 2**20}


def setup_table(skip_big: bool) -> None:
    """Set-up seconds and peak memory per generated size, each in its own process."""
    print(f"{'set-up: map':<22} {'agents':>6} {'generate s':>10} {'make s':>7} {'env+lookups s':>13} "
          f"{'set-up s':>8} {'target':>7} {'':>6} {'peak MB':>8} {'before set-up':>13} {'target':>7} {'':>6}")
    for side, agents, secs_target, mb_target in SETUPS:
        if skip_big and side > 256:
            continue
        t0 = time.perf_counter()
        inst = random_instance(random_map(side, side, DENSITY, seed=0), agents, seed=0, max_steps=1)
        gen = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "cells.npz")
            np.savez(path, starts=inst.starts, goals=inst.goals)
            out = subprocess.run([sys.executable, __file__, "--child", str(side), path], check=True,
                                 capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        mb = f"<= {mb_target:.0f}" if mb_target else "-"
        print(f"{inst.grid.name:<22} {agents:>6} {gen:>10.2f} {r['make']:>7.2f} {r['env']:>13.2f} {r['total']:>8.2f} "
              f"{'<= ' + format(secs_target, 'g'):>7} {verdict(r['total'], secs_target):>6} {r['peak_mb']:>8.0f} "
              f"{r['base_mb']:>13.0f} {mb:>7} {verdict(r['peak_mb'], mb_target):>6}")
        print(f"{'':<22} fields: {r['table_mb']:.0f} MB in the distance table, step limit {r['max_steps']}")


def bfs_table() -> None:
    """64 fields per map: the csgraph BFS against the old numpy BFS, same goals, identical results."""
    print(f"{'BFS: map':<24} {'goals':>5} {'old numpy s':>11} {'csgraph s':>9} {'speed-up':>8} {'identical':>9}")
    for grid in (warehouse_map(), random_map(256, 256, DENSITY, seed=0)):
        free = np.argwhere(~grid.obstacles)
        picks = np.random.default_rng(0).choice(len(free), size=64, replace=False)
        goals = [(int(r), int(c)) for r, c in free[picks]]
        t0 = time.perf_counter()
        old = old_bfs_batch(grid, goals)
        t1 = time.perf_counter()
        grid_graph(grid)  # built once per map and cached, as in use
        t2 = time.perf_counter()
        new = DistanceTable(grid, goals).fields
        t3 = time.perf_counter()
        same = bool(np.array_equal(old, new))
        print(f"{grid.name:<24} {len(goals):>5} {t1 - t0:>11.3f} {t3 - t2:>9.3f} {(t1 - t0) / (t3 - t2):>7.1f}x {str(same):>9}")


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        print(json.dumps(setup_child(int(sys.argv[2]), sys.argv[3])))
        return
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=os.environ.get("LLMDR_DATA"), help="benchmark data (default $LLMDR_DATA)")
    parser.add_argument("--sets", default="paper100/warehouse_64agents",
                        help="comma-separated sets to load, or 'all' for every paper100 set")
    parser.add_argument("--skip-big", action="store_true", help="skip the 2048x2048 set-up (about a minute)")
    args = parser.parse_args()
    if args.data:
        data = Path(args.data)
        sets = (sorted(f"paper100/{p.stem}" for p in (data / "paper100").glob("*.json")) if args.sets == "all"
                else args.sets.split(","))
        load_table(data, sets)
    else:
        print("load: skipped (no --data and no $LLMDR_DATA)")
    print()
    setup_table(args.skip_big)
    print()
    bfs_table()


if __name__ == "__main__":
    main()
