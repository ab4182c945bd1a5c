"""The solvers table: the learned policy alone and with LLMDR, PIBT and LaCAM, on paper100 and on
corridor maps (a maze, a street map, staircases), with who decided each agent-step.

Sets: ``paper100/{warehouse,den312d,random32,random64}_{32,64}agents`` (the first ``--limit``
instances) and the corridor maps of :data:`CORRIDOR_MAPS` at 32 and 64 agents (``--limit`` seeded
instances each, drawn here with :func:`llmdr.random_instance`, seeds 0..limit-1). Methods:
``base`` (the shipped learned policy), ``base+llmdr`` (rule engine, DWL 4, EPL 16, our default
loop), ``pibt`` and ``lacam`` (``--lacam`` spec). Every trajectory is checked with
:func:`llmdr.validate_trajectory`. An instance LaCAM proves ``unsolvable`` is left out of every
method's rates and means and counted in ``unsolv``; LaCAM timeouts stay in (failures) and are counted.

Columns: SR and ISR (%), EL (mean steps, failures at ``max_steps``), EL/LaCAM (the method's mean EL
over the instances both it and LaCAM solved, over LaCAM's there), LB (mean makespan lower bound),
s (seconds per episode), and the shares of active agent-steps (agents off their goal) decided by
the base policy, by strategized-PIBT roles (lead, radiate, yield) and by planned moves (joint
search, LaCAM inside LLMDR); PIBT and LaCAM decide every move themselves (``-``).

Below the table, ``Targets (issue 11, base+llmdr)``: per set, LLMDR's SR and EL against this run's LaCAM (on paper100
SR 100 % and EL within 5 %, on corridor maps SR at least LaCAM's and EL within 10 %), against the issue's absolute
bounds (:data:`EL_BOUNDS`) and, on paper100, the base policy's share (at least 90 %), per set and over every paper100
episode.

    python benchmarks/solvers.py --limit 10 --workers 2 --out results/solvers.json
    python benchmarks/solvers.py --limit 3 --sets warehouse_64agents maze-49-49-1-s0-l0.1_32agents
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

from llmdr import Grid, Instance, RunConfig, load_instance_set, random_instance, run_episode, validate_trajectory
from llmdr.generators import corridor_share, maze_map, staircase_map, street_map
from llmdr.results import METHODS as METHOD_KINDS

PAPER_MAPS = ("warehouse", "den312d", "random32", "random64")
AGENTS = (32, 64)
CORRIDOR_MAPS: dict[str, Callable[[int], Grid]] = {
    "maze": lambda seed: maze_map(49, 49, seed=seed, corridor=1, loops=0.1),
    "street": lambda seed: street_map(64, 64, seed=seed),
    "staircase": lambda seed: staircase_map(48, 48, seed=seed, period=3, gaps=3),
}
"""The corridor maps by kind and map seed; the table's are seed 0's, each a fixed map that takes many
seeded instances, as MovingAI's do (their names carry the seed: ``maze-49-49-1-s0-l0.1``)."""
DEFAULT_LACAM = "lacam:time=2,refine=1"
ROLE_DECIDERS = ("lead", "radiate", "yield")


def method_configs(lacam: str) -> dict[str, RunConfig]:
    """The table's methods, by label (``lacam`` only when :mod:`llmdr` has it)."""
    configs = {
        "base": RunConfig(method="base", policy="learned"),
        "base+llmdr": RunConfig(method="llmdr", policy="learned", detector="rules", detection_window=4, plan_length=16),
        "pibt": RunConfig(method="pibt"),
    }
    if "lacam" in METHOD_KINDS:
        configs["lacam"] = RunConfig(method=lacam)
    return configs


def default_sets(map_seed: int = 0) -> list[str]:
    """Every set name: ``warehouse_32agents`` ... then ``MAPNAME_32agents`` per corridor map (of ``map_seed``)."""
    return expand_sets(["paper100"]) + [f"{name}_{n}agents" for name in corridor_grids(map_seed) for n in AGENTS]


def expand_sets(names: list[str]) -> list[str]:
    """``names`` with ``paper100`` replaced by the paper100 sets of :func:`default_sets` (32 and 64 agents)."""
    paper = [f"{m}_{n}agents" for m in PAPER_MAPS for n in AGENTS]
    return [s for name in names for s in (paper if name == "paper100" else [name])]


@cache
def corridor_grids(map_seed: int = 0) -> dict[str, Grid]:
    """The corridor maps of ``map_seed`` by their names."""
    grids = (make(map_seed) for make in CORRIDOR_MAPS.values())
    return {g.name: g for g in grids}


def corridor_grid(name: str) -> Grid | None:
    """The corridor map called ``name`` (its map seed read off the name's ``-sN`` part), or ``None``."""
    seed = re.search(r"-s(\d+)(?:-|$)", name)
    return corridor_grids(int(seed.group(1)) if seed else 0).get(name)


@lru_cache(maxsize=64)
def load_set(name: str, limit: int, data: str | None) -> tuple[Instance, ...]:
    """The first ``limit`` instances of set ``name`` (paper100 from the data directory, corridor ones drawn).

    Args:
        name: ``MAP_Nagents``; ``MAP`` a paper100 map or a corridor map's name.
        limit: instances (seeds ``0..limit-1`` for corridor sets).
        data: the data directory (``None``: ``$LLMDR_DATA``).
    """
    map_name, agents = name.rsplit("_", 1)
    if map_name in PAPER_MAPS:
        return load_instance_set(f"paper100/{name}", data=data).instances[:limit]
    grid = corridor_grid(map_name)
    if grid is None or not agents.endswith("agents"):
        raise SystemExit(f"unknown set {name!r}; known: {', '.join(default_sets())} (corridor maps of other seeds: -sN)")
    n = int(agents.removesuffix("agents"))
    return tuple(random_instance(grid, n, seed=s, name=f"{name}#{s}") for s in range(limit))


@dataclass(frozen=True)
class Task:
    """One episode to run: a set's instance and a method."""

    set_name: str
    index: int
    method: str
    limit: int
    data: str | None
    lacam: str


def run_task(task: Task) -> dict[str, Any]:
    """Run one episode, validate its trajectory, and return its row (raises on an invalid one)."""
    inst = load_set(task.set_name, task.limit, task.data)[task.index]
    episode = run_episode(inst, method_configs(task.lacam)[task.method])
    validate_trajectory(episode.trajectory.to_dict())
    r = episode.result
    return {
        "set": task.set_name, "index": task.index, "instance": r.instance, "method": task.method,
        "config": episode.trajectory.config, "success": r.success, "isr": r.isr, "steps": r.steps,
        "max_steps": inst.max_steps, "lower_bound": r.lower_bound, "seconds": r.wall_time,
        "decisions": r.extra.get("decisions", {}), "lacam": r.extra.get("lacam"), "validated": True,
        "everyone": everyone_plans(episode.trajectory.events),
    }


def everyone_plans(events: list[dict[str, Any]]) -> dict[str, int]:
    """How many of LLMDR's plans of every agent ran, per trigger (``stall``, ``lag``, ``deadline``, ``refine``,
    ``late``)."""
    counts: dict[str, int] = {}
    for event in events:
        for knot in event.get("info", {}).get("resolver", {}).get("knots", []):
            if "trigger" in knot and knot["status"] == "solved" and knot["steps"] > 0:
                counts[knot["trigger"]] = counts.get(knot["trigger"], 0) + 1
    return counts


def run_all(tasks: list[Task], workers: int) -> list[dict[str, Any]]:
    """Every task's row, in task order, on ``workers`` processes (progress on stderr)."""
    rows: list[dict[str, Any]] = []
    started = time.perf_counter()
    if workers == 1:
        results: Iterable[dict[str, Any]] = map(run_task, tasks)
        return _collect(results, len(tasks), started, rows)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return _collect(pool.map(run_task, tasks, chunksize=1), len(tasks), started, rows)


def _collect(results: Iterable[dict[str, Any]], total: int, started: float, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for row in results:
        rows.append(row)
        if len(rows) % 20 == 0 or len(rows) == total:
            print(f"  {len(rows)}/{total} episodes, {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
    return rows


def unsolvable(rows: list[dict[str, Any]]) -> set[tuple[str, int]]:
    """``(set, index)`` of the instances LaCAM proved unsolvable."""
    return {(r["set"], r["index"]) for r in rows if r["lacam"] and r["lacam"]["status"] == "unsolvable"}


def _pct(x: float) -> str:
    return f"{100 * x:.1f}".removesuffix(".0")


def share_fractions(rows: list[dict[str, Any]]) -> tuple[float, float, float] | None:
    """Policy, roles and planned fractions of the rows' active agent-steps; ``None`` for pure solvers (or none)."""
    total = {k: sum(r["decisions"].get(k, 0) for r in rows) for k in ("policy", *ROLE_DECIDERS, "planned", "solver")}
    active = sum(total.values())
    if active == 0 or total["solver"] == active:
        return None
    roles = sum(total[k] for k in ROLE_DECIDERS)
    return total["policy"] / active, roles / active, total["planned"] / active


def decision_shares(rows: list[dict[str, Any]]) -> tuple[str, str, str]:
    """:func:`share_fractions` as the table shows them (%); ``-`` for pure solvers."""
    found = share_fractions(rows)
    return ("-", "-", "-") if found is None else (_pct(found[0]), _pct(found[1]), _pct(found[2]))


def mean_el_ratio(rows: list[dict[str, Any]], lacam_rows: dict[int, dict[str, Any]]) -> tuple[float, int] | None:
    """Mean EL over the instances both the rows' method and LaCAM solved, divided by LaCAM's mean there, and
    their count (``None``: no such instance)."""
    both = [(r["steps"], lacam_rows[r["index"]]["steps"]) for r in rows
            if r["success"] and r["index"] in lacam_rows and lacam_rows[r["index"]]["success"]]
    if not both:
        return None
    return sum(a for a, _ in both) / sum(b for _, b in both), len(both)


def el_ratio(rows: list[dict[str, Any]], lacam_rows: dict[int, dict[str, Any]]) -> str:
    """:func:`mean_el_ratio` as the table shows it: ``1.037 (100)``, ``-`` without a common solved instance."""
    found = mean_el_ratio(rows, lacam_rows)
    return "-" if found is None else f"{found[0]:.3f} ({found[1]})"


HEADER = ("| Set | Method | SR (%) | ISR (%) | EL | EL/LaCAM | LB | s | policy (%) | roles (%) | planned (%) | unsolv | notes |\n"
          "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")


def set_rows(set_name: str, rows: list[dict[str, Any]], methods: list[str], skip: set[tuple[str, int]]) -> list[str]:
    """The table's lines for one set (one per method)."""
    mine = [r for r in rows if r["set"] == set_name]
    kept = [r for r in mine if (r["set"], r["index"]) not in skip]
    lacam_rows = {r["index"]: r for r in kept if r["method"] == "lacam"}
    n_unsolv = len({r["index"] for r in mine if (r["set"], r["index"]) in skip})
    lines = []
    for method in methods:
        rs = [r for r in kept if r["method"] == method]
        if not rs:
            lines.append(f"| {set_name} | {method} | - | - | - | - | - | - | - | - | - | {n_unsolv} | all unsolvable |")
            continue
        shares = decision_shares(rs)
        lines.append(
            f"| {set_name} | {method} | {_pct(statistics.mean(r['success'] for r in rs))} "
            f"| {_pct(statistics.mean(r['isr'] for r in rs))} | {statistics.mean(r['steps'] for r in rs):.1f} "
            f"| {el_ratio(rs, lacam_rows) if method != 'lacam' else '1.000'} "
            f"| {statistics.mean(r['lower_bound'] for r in rs):.1f} | {statistics.mean(r['seconds'] for r in rs):.2f} "
            f"| {shares[0]} | {shares[1]} | {shares[2]} | {n_unsolv}{'*' if n_unsolv else ''} | {_notes(rs)} |")
    return lines


def _notes(rows: list[dict[str, Any]]) -> str:
    """LaCAM outcomes other than solved (``2 timeout``) and LLMDR's plans of everyone by trigger
    (``everyone: lag 3, stall 1``: plans that ran, over the set's episodes), else empty."""
    counts: dict[str, int] = {}
    plans: dict[str, int] = {}
    for r in rows:
        if r["lacam"] and r["lacam"]["status"] != "solved":
            counts[r["lacam"]["status"]] = counts.get(r["lacam"]["status"], 0) + 1
        for trigger, n in r.get("everyone", {}).items():
            plans[trigger] = plans.get(trigger, 0) + n
    notes = [f"{n} {status}" for status, n in sorted(counts.items())]
    if plans:
        notes.append("everyone: " + ", ".join(f"{t} {n}" for t, n in sorted(plans.items())))
    return ", ".join(notes)


def markdown(rows: list[dict[str, Any]], sets: list[str], methods: list[str]) -> str:
    """The whole table, the corridor maps' sizes and the footnotes."""
    skip = unsolvable(rows)
    lines = [HEADER] + [line for s in sets for line in set_rows(s, rows, methods, skip)]
    maps = [f"`{g.name}` ({g.height}x{g.width}, {int((~g.obstacles).sum())} free cells, "
            f"{_pct(corridor_share(g))} % corridor cells)" for g in corridor_grids().values()]
    lines += ["", "Corridor maps: " + "; ".join(maps) + ".",
              "EL/LaCAM: the method's mean EL over LaCAM's on the instances both solved (their count). "
              "unsolv: instances LaCAM proved unsolvable, left out of every row of the set (marked *). "
              "Decision shares: active agent-steps (agents off their goal); `-`: the solver decides every move. "
              "notes: LaCAM's outcomes other than solved; `everyone`: LLMDR's plans of every agent that ran, by trigger. "
              f"Every one of the {len(rows)} trajectories passed llmdr.validate_trajectory."]
    return "\n".join(lines)


LLMDR = "base+llmdr"
EL_BOUNDS = {"warehouse_64agents": 193.0, "den312d_64agents": 124.0, "random32_64agents": 50.0, "random64_64agents": 100.5}
"""Issue 11's bounds on LLMDR's mean EL: 5 % over the means of lacam3 (C++, 1 s, one thread) that the issue measured,
beside the ratio to this run's LaCAM (ours, anytime: shorter than lacam3's on den312d-64)."""
PAPER_EL_RATIO, CORRIDOR_EL_RATIO, POLICY_SHARE = 1.05, 1.10, 0.90


def _met(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def target_lines(rows: list[dict[str, Any]], sets: list[str]) -> list[str]:
    """Issue 11's targets, each with this run's figure: on every paper100 set, LLMDR's SR 100 % and mean EL within
    5 % of LaCAM's (and under :data:`EL_BOUNDS`); on every corridor set, SR at least LaCAM's and EL within 10 %;
    the base policy's share of active agent-steps at least 90 %, per paper100 set and over all of them.
    Empty without ``base+llmdr`` rows (the EL targets also need ``lacam``'s)."""
    skip = unsolvable(rows)
    kept = [r for r in rows if (r["set"], r["index"]) not in skip]
    mine = [r for r in kept if r["method"] == LLMDR]
    if not mine:
        return []
    lines = ["", "Targets (issue 11, base+llmdr):"]
    paper = [s for s in sets if s.rsplit("_", 1)[0] in PAPER_MAPS]
    for name in sets:
        rs = [r for r in mine if r["set"] == name]
        lacam_rows = {r["index"]: r for r in kept if r["set"] == name and r["method"] == "lacam"}
        if not rs:
            continue
        sr = statistics.mean(r["success"] for r in rs)
        el = statistics.mean(r["steps"] for r in rs)
        found = mean_el_ratio(rs, lacam_rows)
        ratio = None if found is None else found[0]
        bound = PAPER_EL_RATIO if name in paper else CORRIDOR_EL_RATIO
        text = f"- {name}: SR {_pct(sr)} %, EL {el:.1f}"
        if lacam_rows:
            lacam_sr = statistics.mean(r["success"] for r in lacam_rows.values())
            want_sr = 1.0 if name in paper else lacam_sr
            ok = sr >= want_sr and ratio is not None and ratio <= bound
            text += (f", EL over this run's LaCAM {'-' if ratio is None else f'{ratio:.3f}'} (SR >= {_pct(want_sr)} % "
                     f"and <= {bound:.2f}: {_met(ok)})")
        if name in EL_BOUNDS:
            text += (f"; EL <= {EL_BOUNDS[name]:g} (the issue's bound, 5 % over lacam3's mean): "
                     f"{_met(sr == 1.0 and el <= EL_BOUNDS[name])}")
        if name in paper:
            text += f"; policy share {_share_target(rs)}"
        lines.append(text)
    on_paper = [r for r in mine if r["set"] in paper]
    if on_paper:
        lines.append(f"- policy share over the {len(on_paper)} paper100 episodes' active agent-steps: {_share_target(on_paper)}")
    return lines


def _share_target(rows: list[dict[str, Any]]) -> str:
    """The base policy's share of the rows' active agent-steps against :data:`POLICY_SHARE`: ``92.4 % (>= 90 %: met)``."""
    found = share_fractions(rows)
    share = 0.0 if found is None else found[0]  # no active agent-step: the policy decided none
    return f"{_pct(share)} % (>= {_pct(POLICY_SHARE)} %: {_met(share >= POLICY_SHARE)})"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--limit", type=int, default=25, help="instances per set (default 25)")
    parser.add_argument("--sets", nargs="+", default=None,
                        help="set names, or paper100 for its eight 32- and 64-agent sets (default: every set)")
    parser.add_argument("--methods", nargs="+", default=None, help="method labels (default: all)")
    parser.add_argument("--lacam", default=DEFAULT_LACAM, help=f"the LaCAM spec (default {DEFAULT_LACAM})")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--data", default=None, help="benchmark data directory (default $LLMDR_DATA)")
    parser.add_argument("--out", type=Path, default=None, help="write the raw rows as JSON here")
    parser.add_argument("--table-from", type=Path, default=None, help="print the table of rows written by --out, run nothing")
    args = parser.parse_args(argv)
    if args.limit < 1 or args.workers < 1:
        parser.error("--limit and --workers must be >= 1")
    known = list(method_configs(args.lacam))
    args.methods = args.methods or known
    if unknown := [m for m in args.methods if m not in known]:
        parser.error(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(known)}")
    args.sets = expand_sets(args.sets) if args.sets else default_sets()
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.table_from is not None:
        doc = json.loads(args.table_from.read_text())
        print(markdown(doc["rows"], doc["sets"], doc["methods"]))
        print("\n".join(target_lines(doc["rows"], doc["sets"])))
        print(f"\n{len(doc['rows'])} episodes; --limit {doc['limit']}, LaCAM {doc['lacam']}")
        return
    tasks = [Task(s, i, m, args.limit, args.data, args.lacam) for s in args.sets
             for i in range(len(load_set(s, args.limit, args.data))) for m in args.methods]
    started = time.perf_counter()
    rows = run_all(tasks, args.workers)
    print(markdown(rows, args.sets, args.methods))
    print("\n".join(target_lines(rows, args.sets)))
    print(f"\n{len(rows)} episodes in {time.perf_counter() - started:.0f} s on {args.workers} worker(s); "
          f"--limit {args.limit}, LaCAM {args.lacam if 'lacam' in args.methods else 'not run'}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        doc = {"format": "llmdr-solvers/1", "limit": args.limit, "lacam": args.lacam, "sets": args.sets,
               "methods": args.methods, "rows": rows}
        args.out.write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
