"""Export the POGEMA benchmark's MAPF instances as llmdr instance sets (needs the pogema extra).

    python benchmarks/pogema_instances.py --out pogema-sets --sets warehouse,random,mazes [--limit 8]

The same as ``llmdr pogema export``; the files are what ``src/llmdr/configs/pogema.yaml`` reads
(``LLMDR_POGEMA_SETS``, default ``pogema-sets``).
"""

from __future__ import annotations

import argparse
import time

from llmdr.integrations.pogema import BENCHMARK_AGENTS, export_set


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="pogema-sets")
    parser.add_argument("--sets", default="warehouse,random,mazes")
    parser.add_argument("--agents", default=None, help="comma-separated team sizes (default: the benchmark's)")
    parser.add_argument("--limit", type=int, default=None, help="first N instances per set (default: 128)")
    args = parser.parse_args()
    for kind in args.sets.split(","):
        sizes = [int(a) for a in args.agents.split(",")] if args.agents else BENCHMARK_AGENTS[kind]
        for n in sizes:
            t0 = time.perf_counter()
            path = export_set(kind, n, args.out, args.limit)
            print(f"{path}  ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
