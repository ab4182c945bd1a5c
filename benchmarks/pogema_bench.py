"""CSR / ISR / SoC / makespan on the POGEMA benchmark's sets under two sets of rules, with the
published numbers quoted beside ours (needs the pogema extra for the A* policy and the export).

    python benchmarks/pogema_bench.py --sets-dir pogema-sets --set warehouse --agents 32,64,192 --limit 8

Rules (``--semantics``, both by default):

* ``dhc``: the POGEMA benchmark's own MAPF protocol (``on_target="nothing"``,
  ``collision_system="soft"``, 128 steps), under which the quoted numbers were measured. llmdr's
  ``dhc`` rules are that protocol step for step (``tests/test_pogema.py`` runs both environments
  on the same random joint actions), so this table is like for like with the quoted rows.
* ``pogema``: POGEMA's default MAPF task (``on_target="finish"``: an agent leaves the map on its
  target; ``collision_system="priority"``: an agent may only follow a lower-indexed one). Stricter:
  a plan made under the first rules (LaCAM's, PIBT's) loses every move whose follower comes first.

Methods: ``learned`` and ``pogema:astar``, each alone (``base``) and with LLMDR, and ``lacam``
(no policy); every trajectory is checked by the validator under its rules. An episode that
raises is counted (``errors``) as a failure. Missing set files are exported first.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from llmdr import RunConfig, load_instance_set, run_episode
from llmdr.integrations.pogema import PUBLISHED_CSR, PUBLISHED_SOURCE, export_set
from llmdr.validator import validate_trajectory

METHODS = (("learned", "base"), ("learned", "llmdr"), ("pogema:astar", "base"), ("pogema:astar", "llmdr"),
           ("greedy", "lacam"))
RULES = {"dhc": "the benchmark's MAPF protocol (on_target nothing, soft collisions) = llmdr's dhc rules",
         "pogema": "POGEMA's default MAPF task (on_target finish, priority collisions)"}


def run_cell(instances: tuple, policy: str, method: str, paper: bool, semantics: str) -> dict[str, float]:
    """Episodes of one method on a list of instances: mean CSR, ISR, SoC, makespan (solved), s/episode."""
    rows, errors, t0 = [], 0, time.perf_counter()
    config = (RunConfig.paper if paper and method == "llmdr" else RunConfig)(method=method, policy=policy,
                                                                            semantics=semantics)
    for inst in instances:
        try:
            ep = run_episode(inst, config)
            validate_trajectory(ep.trajectory.to_dict())
            rows.append(ep.result.pogema_metrics())
        except Exception as exc:  # counted, shown once: a benchmark keeps going
            errors += 1
            print(f"  error on {inst.name}: {type(exc).__name__}: {exc}")
            rows.append({"CSR": 0.0, "ISR": float("nan"), "SoC": float("nan"), "makespan": None})
    spans = [r["makespan"] for r in rows if r["makespan"] is not None]
    return {"CSR": float(np.mean([r["CSR"] for r in rows])), "ISR": float(np.nanmean([r["ISR"] for r in rows])),
            "SoC": float(np.nanmean([r["SoC"] for r in rows])), "makespan": float(np.mean(spans)) if spans else float("nan"),
            "errors": errors, "s": (time.perf_counter() - t0) / max(1, len(rows))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets-dir", default="pogema-sets")
    parser.add_argument("--set", default="warehouse")
    parser.add_argument("--agents", default="32,64,192")
    parser.add_argument("--limit", type=int, default=8)
    parser.add_argument("--semantics", default="dhc,pogema", help="comma-separated: dhc (the benchmark's protocol), pogema")
    parser.add_argument("--paper", action="store_true", help="the paper's LLMDR loop (no escalation)")
    args = parser.parse_args()
    quoted = PUBLISHED_CSR.get(args.set, {})
    source = f"; quoted: {PUBLISHED_SOURCE}" if quoted else ""
    print(f"set {args.set}, first {args.limit} instances{source}")
    for semantics in args.semantics.split(","):
        print(f"\nsemantics {semantics}: {RULES[semantics]}")
        print(f"{'agents':>6} {'method':<22} {'CSR':>5} {'ISR':>6} {'SoC':>8} {'mksp':>6} {'err':>3} {'s/ep':>6}")
        for n in (int(a) for a in args.agents.split(",")):
            table_rows(args, n, semantics, quoted if semantics == "dhc" else {})


def table_rows(args: argparse.Namespace, n: int, semantics: str, quoted: dict[str, dict[int, float]]) -> None:
    """Print the rows of one agent count: every method measured, then the quoted ones."""
    path = Path(args.sets_dir) / f"pogema_{args.set}_{n}agents.json"
    if not path.is_file():
        export_set(args.set, n, args.sets_dir)
    instances = load_instance_set(path).instances[: args.limit]
    for policy, method in METHODS:
        m = run_cell(instances, policy, method, args.paper, semantics)
        label = {"base": policy, "lacam": "lacam"}.get(method, f"{policy}+llmdr")
        print(f"{n:>6} {label:<22} {m['CSR']:>5.2f} {m['ISR']:>6.3f} {m['SoC']:>8.1f} {m['makespan']:>6.1f} "
              f"{m['errors']:>3} {m['s']:>6.2f}", flush=True)
    for name, table in quoted.items():
        if n in table:
            print(f"{n:>6} {name + ' (quoted)':<22} {table[n]:>5.2f}")


if __name__ == "__main__":
    main()
