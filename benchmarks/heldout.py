"""LLMDR on generated instances that are not in ``../shared``: does a figure hold off the benchmark files?

Each kind draws new instances (``llmdr.random_instance``, seeds 5000, 5001, ...) on a map:

* ``den312d``: the paper's den312d map (read from the data directory), 64 agents, new starts and goals;
* ``random48``: a generated 48x48 random map (density 0.2, map seed 11), 96 agents;
* ``warehouse``: the paper's warehouse layout (``llmdr.warehouse_map``), 64 agents;
* ``maze2``: a generated maze with two-wide corridors and loops (``maze_map(49, 49, seed=5, corridor=2,
  loops=0.4)``), 48 agents.

For each policy spec it runs ``base+llmdr`` (rules, DWL 4, EPL 16: the solvers table's), and LaCAM
(``lacam:time=2,refine=1``) once per instance, and prints SR, EL, EL over LaCAM's on the same instances and the
share of agent-steps the base policy decided. Every trajectory is validated.

    python benchmarks/heldout.py                                          # the shipped policy, 24 a kind
    python benchmarks/heldout.py --limit 8 --policies learned learned:weights=ordered --kinds warehouse maze2
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from functools import cache
from typing import Any

import solvers

from llmdr import random_instance, random_map, run_episode, validate_trajectory, warehouse_map
from llmdr.errors import MapFormatError
from llmdr.generators import maze_map
from llmdr.grid import Grid, read_map
from llmdr.instance import Instance, data_dir

KINDS = {"den312d": (64, 256), "random48": (96, 256), "warehouse": (64, 512), "maze2": (48, 384)}
"""Agents and step limit of each kind."""
FIRST_SEED = 5000
LACAM = solvers.DEFAULT_LACAM


@cache
def kind_grid(kind: str, data: str | None) -> Grid:
    """The map of ``kind`` (den312d from ``data`` or ``$LLMDR_DATA``)."""
    if kind == "den312d":
        try:
            return read_map(data_dir(data) / "maps" / "den312d.map")
        except (FileNotFoundError, MapFormatError) as exc:
            raise SystemExit(f"den312d needs the data directory's map (--data or $LLMDR_DATA): {exc}") from None
    if kind == "random48":
        return random_map(48, 48, 0.2, seed=11)
    if kind == "warehouse":
        return warehouse_map()
    if kind == "maze2":
        return maze_map(49, 49, seed=5, corridor=2, loops=0.4)
    raise SystemExit(f"unknown kind {kind!r}; known: {', '.join(KINDS)}")


def kind_instance(kind: str, index: int, data: str | None) -> Instance:
    """Instance ``index`` of ``kind``."""
    agents, steps = KINDS[kind]
    return random_instance(kind_grid(kind, data), agents, seed=FIRST_SEED + index, max_steps=steps)


def run_one(task: tuple[str, int, str, str | None]) -> dict[str, Any]:
    """One episode: (kind, index, policy spec or ``lacam``, data) -> its row."""
    kind, index, policy, data = task
    configs = solvers.method_configs(LACAM)
    config = configs["lacam"] if policy == "lacam" else replace(configs["base+llmdr"], policy=policy)
    episode = run_episode(kind_instance(kind, index, data), config)
    validate_trajectory(episode.trajectory.to_dict())
    r = episode.result
    return {"kind": kind, "index": index, "policy": policy, "success": r.success, "steps": r.steps,
            "decisions": r.extra.get("decisions", {})}


def summary(rows: list[dict[str, Any]], lacam: dict[int, int]) -> str:
    """SR, EL, EL over LaCAM's (summed over the same instances) and the base policy's share
    (:func:`solvers.share_fractions`)."""
    shares = solvers.share_fractions(rows)
    share = "    -" if shares is None else f"{100 * shares[0]:5.1f} %"
    ratio = sum(r["steps"] for r in rows) / sum(lacam[r["index"]] for r in rows)
    sr = 100 * sum(r["success"] for r in rows) / len(rows)
    return f"SR {sr:5.1f} %  EL {sum(r['steps'] for r in rows) / len(rows):7.2f}  EL/LaCAM {ratio:.3f}  policy share {share}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", nargs="+", default=list(KINDS), choices=list(KINDS))
    ap.add_argument("--policies", nargs="+", default=["learned"], help="policy specs run with LLMDR")
    ap.add_argument("--limit", type=int, default=24, help="instances per kind")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", default=None, help="data directory, for den312d's map (default $LLMDR_DATA)")
    args = ap.parse_args(argv)
    tasks = [(k, i, p, args.data) for k in args.kinds for p in ("lacam", *args.policies) for i in range(args.limit)]
    t0 = time.monotonic()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run_one, tasks, chunksize=2))
    print(f"generated instances (seeds {FIRST_SEED}...), {args.limit} a kind, base+llmdr against {LACAM}; "
          "every trajectory validated")
    for kind in args.kinds:
        lacam = {r["index"]: r["steps"] for r in rows if r["kind"] == kind and r["policy"] == "lacam"}
        for policy in args.policies:
            picked = [r for r in rows if r["kind"] == kind and r["policy"] == policy]
            print(f"{kind:10s} {policy:28s} {summary(picked, lacam)}")
    print(f"{len(rows)} episodes in {time.monotonic() - t0:.0f} s on {args.workers} worker(s)")


if __name__ == "__main__":
    main()
