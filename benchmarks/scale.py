"""The ``scale`` bench config, timed per size: seconds per episode, ms per executed step, peak memory, SR, EL, LB.

Runs the shipped ``scale`` config (the warehouse at 128/256/512 agents, 256x256 random maps
at 256/512/1,024 agents; methods base, base+llmdr(rules), pibt, lacam) through
:func:`llmdr.bench.run_bench`, exactly as ``llmdr bench scale`` does (instances generated
and cached, one results row per episode), then prints one line per (size, method):

* ``s/episode``: mean wall time of an episode in its worker (set-up, e.g. distance fields
  and the policy's reset, included; planning and worker start-up not);
* ``ms/step``: the method's wall time summed over the size's episodes, divided by the
  executed steps summed (a failed episode counts every step it ran, up to max_steps);
  ``x base``: that figure over the base policy's at the same size;
* ``loop ms/step``, ``loop x base``: the same of the step loop alone (each row's ``loop_time``:
  the method's run, without the set-up), the figure issue 12's per-step target is judged on
  (``benchmarks/resolver_speed.py`` times the same loop, one episode at a time, on other instances);
* ``peak MiB``: the largest peak resident memory of the worker during one episode
  (``/proc/self/status`` VmHWM, reset before each episode; the process's own footprint,
  imports and the model, included; Linux only; the instances are drawn in a child process
  before the run, so planning leaves nothing in it);
* ``SR`` (%), ``EL`` (mean episode length, a failure counting max_steps), ``LB`` (mean
  makespan lower bound, the longest single-agent shortest path).

Usage::

    python benchmarks/scale.py                              # 10 instances per size, 1 worker
    python benchmarks/scale.py --instances 2 --sizes warehouse:128,random:256 --methods base,base+llmdr(rules)
    python benchmarks/scale.py --ray local --workers 2      # the same on a local Ray instance
    python benchmarks/scale.py --json results/scale_timing.json

``--sizes`` takes team sizes (``256``: every map at 256) or ``MAP:N`` with MAP a prefix of the
map name (``warehouse:512``, ``random:1024``). Timings on a shared machine are noisy: compare
figures of one run only (``x base`` is measured in the same run).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from llmdr.bench import BenchConfig, load_bench_config, parse_method, read_results, run_bench, split_methods
from llmdr.bench.config import GeneratedSet, is_generated, parse_generated

BASE = "base"
MAX_X_BASE = 1.5  # issue 12: LLMDR per executed step at most 1.5x the base policy alone ...
MIN_SR = 95.0  # ... with SR >= 95 % (on 10 generated instances per size)


def wanted(gs: GeneratedSet, sizes: Sequence[str]) -> bool:
    """Whether ``gs`` is among ``sizes`` (``N`` or ``MAP:N``; empty: all)."""
    if not sizes:
        return True
    for token in sizes:
        prefix, _, n = token.rpartition(":")
        if int(n) == gs.agents and gs.map.startswith(prefix):
            return True
    return False


def scale_config(instances: int | None, sizes: Sequence[str], methods: str | None) -> BenchConfig:
    """The shipped ``scale`` config with ``instances`` per size, the chosen sizes and methods."""
    cfg = load_bench_config("scale")
    sets = []
    for spec in cfg.sets:
        gs = parse_generated(spec) if is_generated(spec) else None
        if gs is None or not wanted(gs, sizes):
            continue
        sets.append((replace(gs, instances=instances) if instances else gs).spec)
    if not sets:
        raise SystemExit(f"--sizes {','.join(sizes)} matches no set of the scale config: {list(cfg.sets)}")
    chosen = tuple(parse_method(m) for m in split_methods(methods)) if methods else cfg.methods
    return replace(cfg, sets=tuple(sets), methods=chosen)


def summarise(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per (set, method), in the order of the rows: the figures of the module docstring."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in episodes:
        groups[(r["set"], r["method"])].append(r)
    out = []
    for (set_id, method), rows in groups.items():
        ok = [r for r in rows if not r.get("error")]
        wall, steps = sum(r["wall_time"] for r in ok), sum(r["steps"] for r in ok)
        loops = [r.get("loop_time") for r in ok]
        loop = sum(loops) if ok and all(t is not None for t in loops) else None  # older rows have none
        peaks = [r["peak_rss_mb"] for r in ok if r.get("peak_rss_mb") is not None]
        out.append({
            "set": set_id, "map": rows[0]["map"], "agents": rows[0]["agents"], "method": method,
            "episodes": len(ok), "errors": len(rows) - len(ok),
            "s_per_episode": wall / len(ok) if ok else None,
            "ms_per_step": 1e3 * wall / steps if steps else None,
            "loop_ms_per_step": 1e3 * loop / steps if steps and loop is not None else None,
            "peak_rss_mb": max(peaks) if peaks else None,
            "sr": 100.0 * sum(bool(r["success"]) for r in ok) / len(ok) if ok else None,
            "el": sum(r["steps"] for r in ok) / len(ok) if ok else None,
            "lb": sum(r["lower_bound"] for r in ok) / len(ok) if ok else None,
        })
    return [{**e, "x_base": _over_base(e, out), "loop_x_base": _over_base(e, out, "loop_ms_per_step")} for e in out]


def _over_base(entry: dict[str, Any], entries: Sequence[dict[str, Any]], figure: str = "ms_per_step") -> float | None:
    """``entry``'s ``figure`` (ms/step) over the base policy's on the same set (``None`` without both)."""
    base = next((e for e in entries if e["set"] == entry["set"] and e["method"] == BASE), None)
    if base is None or not base[figure] or entry[figure] is None:
        return None
    return float(entry[figure] / base[figure])


def ordered(entries: Sequence[dict[str, Any]], cfg: BenchConfig) -> list[dict[str, Any]]:
    """``entries`` in the config's set order, then its method order (a Ray run finishes in any order)."""
    methods = [m.label for m in cfg.methods]
    key = lambda e: (cfg.sets.index(e["set"]) if e["set"] in cfg.sets else len(cfg.sets),  # noqa: E731
                     methods.index(e["method"]) if e["method"] in methods else len(methods))
    return sorted(entries, key=key)


def _f(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def table(entries: Sequence[dict[str, Any]]) -> str:
    """The Markdown table of :func:`summarise`'s entries."""
    lines = ["| map | agents | method | episodes | s/episode | ms/step | x base | loop ms/step | loop x base "
             "| peak MiB | SR % | EL | LB |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for e in entries:
        errors = f" ({e['errors']} errors)" if e["errors"] else ""
        lines.append(
            f"| {e['map']} | {e['agents']} | {e['method']} | {e['episodes']}{errors} | {_f(e['s_per_episode'], '.2f')} "
            f"| {_f(e['ms_per_step'], '.2f')} | {_f(e['x_base'], '.2f')} | {_f(e['loop_ms_per_step'], '.2f')} "
            f"| {_f(e['loop_x_base'], '.2f')} | {_f(e['peak_rss_mb'], '.0f')} "
            f"| {_f(e['sr'], '.0f')} | {_f(e['el'], '.1f')} | {_f(e['lb'], '.1f')} |"
        )
    return "\n".join(lines)


def targets(entries: Sequence[dict[str, Any]]) -> str:
    """Issue 12's targets per size for each LLMDR column: per executed step <= 1.5x base (the step loop's figure;
    the whole episode's where the rows have no loop time), SR >= 95 %."""
    lines = []
    for e in entries:
        if "llmdr" not in e["method"] or e["x_base"] is None or e["sr"] is None:
            continue
        ratio, what = ((e["loop_x_base"], "in the step loop") if e["loop_x_base"] is not None
                       else (e["x_base"], "whole episodes"))
        speed = "met" if ratio <= MAX_X_BASE else "not met"
        sr = "met" if e["sr"] >= MIN_SR else "not met"
        whole = f"; whole episodes {e['x_base']:.2f}x" if e["loop_x_base"] is not None else ""
        lines.append(f"- {e['map']}, {e['agents']} agents, {e['method']}: {ratio:.2f}x base per executed step {what} "
                     f"(target <= {MAX_X_BASE}x: {speed}{whole}); SR {e['sr']:.0f} % over {e['episodes']} "
                     f"(target >= {MIN_SR:.0f} %: {sr})")
    return "\n".join(lines)


def generate_elsewhere(cfg: BenchConfig) -> float:
    """Write the config's generated sets to the cache in a child process; its wall seconds.

    With one worker the episodes run in this process; drawing the instances here first would
    leave their memory in the peak of the first episode.
    """
    code = ("import sys, json; from llmdr.bench import config_from_dict; from llmdr.bench.execute import generated_files;"
            " generated_files(config_from_dict(json.loads(sys.argv[1])), None)")
    doc = {"name": cfg.name, "sets": list(cfg.sets), "methods": ["pibt"], "limit": cfg.limit}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, json.dumps(doc)], check=True)
    return time.perf_counter() - t0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--instances", type=int, default=None, help="instances per size (default: the config's, 10)")
    ap.add_argument("--sizes", default="", help="comma-separated N or MAP:N, e.g. warehouse:128,random:1024 (default: all)")
    ap.add_argument("--methods", default=None, help="comma-separated methods (default: the config's)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (default 1: one episode at a time)")
    ap.add_argument("--ray", default=None, help="run on Ray: local, auto or HOST:PORT")
    ap.add_argument("--out", type=Path, default=None, help="results JSONL (default: a fresh temporary file)")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary entries here")
    a = ap.parse_args(argv)
    cfg = scale_config(a.instances, [s.strip() for s in a.sizes.split(",") if s.strip()], a.methods)
    out = a.out or Path(tempfile.mkdtemp(prefix="llmdr-scale-")) / "scale.jsonl"
    generation = generate_elsewhere(cfg)
    t0 = time.perf_counter()
    run = run_bench(cfg, out, workers=a.workers, ray_address=a.ray)
    wall = time.perf_counter() - t0
    entries = ordered(summarise(read_results(out).episodes), cfg)
    backend = f"Ray ({a.ray})" if a.ray else f"{a.workers} worker(s)"
    print(f"## scale: {len(cfg.sets)} sizes x {len(cfg.methods)} methods, {run.episodes} episodes in {wall:.1f} s "
          f"({backend}; instances drawn or read from the cache in {generation:.1f} s before; results {out})\n")
    print(table(entries))
    if any("llmdr" in e["method"] for e in entries):
        print("\nTargets (issue 12):\n" + targets(entries))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"config": cfg.to_dict(), "wall_s": wall, "generation_s": generation,
                                      "entries": entries}, indent=1))
    return 0 if run.complete else 1


if __name__ == "__main__":
    sys.exit(main())
