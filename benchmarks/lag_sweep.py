"""Sweep the settings of LLMDR's complete escalation and see what each costs in EL and in the policy's share.

Issue 11 asks for two things that pull apart: EL within 10 % of LaCAM's on corridor maps (where the
learned policy is slow and a plan of every agent from LaCAM is what saves the episode), and the base
policy deciding at least 90 % of agent-steps on paper100. When a plan of everyone starts is set by
module constants of :mod:`llmdr.strategies` (``LAG_WINDOW``, ``LAG_RATE``, ``LAG_OVER``, on maps of
one-wide corridors ``CORRIDOR_SHARE`` and ``CORRIDOR_LAG_WINDOW``/``_RATE``/``_OVER``,
``LAG_AGENT_NODES``, ``LAG_BETWEEN``, ``STALL_STEPS``, ...), and which agents a plan of everyone hands back to the
policy by ``RELEASE``, ``RELEASE_SLACK``, ``RELEASE_EVERY``, ``RELEASE_AGENTS`` and ``RELEASE_TRAILING``. This script runs ``base+llmdr`` (the
solvers table's configuration) with each variant of those constants on the chosen sets, and LaCAM
once per instance, and prints per set and variant: SR, EL, EL over LaCAM's on the instances both
solved, the shares of agent-steps decided by the policy and by plans, the plans of everyone that
ran, and seconds per episode. Every trajectory is validated.

A variant is a JSON object of constant names and values (``{}``: the shipped settings); a lower-case
name is a field of :class:`llmdr.RunConfig` for the ``base+llmdr`` episodes instead (``{"policy":
"learned:temperature=0"}``, ``{"plan_length": 8}``). It is an experiment harness: the constants are
set in each worker process before its episodes, nothing in the package changes.

    python benchmarks/lag_sweep.py --limit 16 --variant '{}' --variant '{"LAG_OVER": 1.0}'
    python benchmarks/lag_sweep.py --sets den312d_64agents maze-49-49-1-s1-l0.1_64agents --variant '{}'

Sets are the solvers table's (``python benchmarks/solvers.py --help``); corridor maps of another
map seed are named with it (``street-64-64-3-7-s1_32agents``), so a setting can be checked on maps
it was not chosen on.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import solvers

from llmdr import RunConfig, run_episode, validate_trajectory

DEFAULT_SETS = ("den312d_64agents", "warehouse_64agents", "maze-49-49-1-s0-l0.1_32agents",
                "staircase-48-48-3-g3-s0_64agents")


@dataclass(frozen=True)
class Run:
    """One episode: a set's instance, a method label of the solvers table, a variant (JSON)."""

    set_name: str
    index: int
    method: str
    variant: str
    limit: int
    data: str | None
    lacam: str


def check_variant(variant: dict[str, Any]) -> None:
    """``SystemExit`` when a name of ``variant`` is neither a constant of :mod:`llmdr.strategies` (upper case)
    nor a field of :class:`~llmdr.RunConfig` (lower case: ``policy``, ``plan_length``, ...)."""
    import llmdr.strategies as strategies

    fields = {f.name for f in dataclasses.fields(RunConfig)}
    for name in variant:
        if name.isupper() and hasattr(strategies, name):
            continue
        if name.islower() and name in fields and name != "method":
            continue
        raise SystemExit(f"unknown setting {name!r}: not a constant of llmdr.strategies nor a RunConfig field")


def constants(variant: dict[str, Any]) -> dict[str, Any]:
    """The variant's constants of :mod:`llmdr.strategies` (its upper-case names)."""
    return {k: v for k, v in variant.items() if k.isupper()}


def variant_config(config: RunConfig, variant: dict[str, Any]) -> RunConfig:
    """``config`` with the variant's :class:`~llmdr.RunConfig` fields (its lower-case names)."""
    return dataclasses.replace(config, **{k: v for k, v in variant.items() if k.islower()})


def apply_variant(variant: dict[str, Any]) -> None:
    """Set :mod:`llmdr.strategies`' constants to ``variant``'s values (checked by :func:`check_variant`)."""
    import llmdr.strategies as strategies

    check_variant(variant)
    for name, value in constants(variant).items():
        setattr(strategies, name, value)


_SHIPPED: dict[str, Any] = {}


def run_one(run: Run) -> dict[str, Any]:
    """One validated episode's row (the variant applied for it, then the shipped values restored)."""
    import llmdr.strategies as strategies

    variant = json.loads(run.variant)
    for name in constants(variant):
        _SHIPPED.setdefault(name, getattr(strategies, name, None))
    apply_variant(variant)
    try:
        inst = solvers.load_set(run.set_name, run.limit, run.data)[run.index]
        episode = run_episode(inst, variant_config(solvers.method_configs(run.lacam)[run.method], variant))
    finally:
        apply_variant({k: _SHIPPED[k] for k in constants(variant)})
    validate_trajectory(episode.trajectory.to_dict())
    r = episode.result
    return {"set": run.set_name, "index": run.index, "method": run.method, "variant": run.variant,
            "success": r.success, "steps": r.steps, "seconds": r.wall_time,
            "decisions": r.extra.get("decisions", {}), "everyone": solvers.everyone_plans(episode.trajectory.events)}


def summary(rows: list[dict[str, Any]], set_name: str, variant: str, lacam: dict[int, int | None]) -> str:
    """One line of the table: a set under a variant."""
    mine = [r for r in rows if r["set"] == set_name and r["variant"] == variant and r["method"] == "base+llmdr"]
    both = [(r["steps"], lacam[r["index"]]) for r in mine if r["success"] and lacam.get(r["index"])]
    ratio = f"{sum(a for a, _ in both) / sum(b for _, b in both):.3f}" if both else "-"
    total = {k: sum(r["decisions"].get(k, 0) for r in mine) for k in ("policy", *solvers.ROLE_DECIDERS, "planned")}
    active = sum(total.values()) or 1
    plans: dict[str, int] = {}
    for r in mine:
        for trigger, n in r["everyone"].items():
            plans[trigger] = plans.get(trigger, 0) + n
    everyone = ", ".join(f"{t} {n}" for t, n in sorted(plans.items())) or "-"
    return (f"| {set_name} | `{variant}` | {100 * statistics.mean(r['success'] for r in mine):.0f} "
            f"| {statistics.mean(r['steps'] for r in mine):.1f} | {ratio} | {100 * total['policy'] / active:.1f} "
            f"| {100 * total['planned'] / active:.1f} | {everyone} | {statistics.mean(r['seconds'] for r in mine):.2f} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", default=list(DEFAULT_SETS), help="set names (solvers.py's)")
    parser.add_argument("--variant", action="append", default=None, help="JSON object of settings (repeatable; default: {})")
    parser.add_argument("--limit", type=int, default=16, help="instances per set (default 16)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--lacam", default=solvers.DEFAULT_LACAM, help=f"the LaCAM reference (default {solvers.DEFAULT_LACAM})")
    parser.add_argument("--data", default=None, help="benchmark data directory (default $LLMDR_DATA)")
    args = parser.parse_args(argv)
    variants = [json.dumps(json.loads(v), sort_keys=True) for v in (args.variant or ["{}"])]
    for v in variants:
        if not isinstance(json.loads(v), dict):
            parser.error(f"--variant {v}: expected a JSON object")
        check_variant(json.loads(v))
    runs = [Run(s, i, m, v, args.limit, args.data, args.lacam) for s in args.sets
            for i in range(len(solvers.load_set(s, args.limit, args.data)))
            for m, v in [("lacam", "{}"), *(("base+llmdr", v) for v in variants)]]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(run_one, runs, chunksize=1))
    print("| Set | variant | SR (%) | EL | EL/LaCAM | policy (%) | planned (%) | everyone | s |")
    print("|---|---|---:|---:|---:|---:|---:|---|---:|")
    for s in args.sets:
        lacam = {r["index"]: (r["steps"] if r["success"] else None) for r in rows if r["set"] == s and r["method"] == "lacam"}
        for v in variants:
            print(summary(rows, s, v, lacam))
    print(f"\n{len(rows)} episodes in {time.perf_counter() - started:.0f} s on {args.workers} worker(s); --limit {args.limit}, "
          f"LaCAM {args.lacam}; every trajectory passed llmdr.validate_trajectory")


if __name__ == "__main__":
    main()
