"""Benchmark a base policy on paper100: alone, PIBT-shielded and with LLMDR (rule detector); and its speed.

Usage::

    python benchmarks/base_models.py                      # the shipped policy, all 20 settings
    python benchmarks/base_models.py --limit 10 --workers 2 --markdown results/base_models.md

Prints a markdown table (SR %, mean EL per method and setting) and the policy's time per
step (observation + inference) for 64 and 256 agents on the warehouse map. ``--json``
writes every episode's result.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from llmdr import Env, RunConfig, load_instance_set, make_policy, random_instance, run_episode, warehouse_map
from llmdr.policies import greedy_actions

MAPS = ("random32", "random64", "den312d", "warehouse")
AGENTS = (4, 8, 16, 32, 64)
METHODS = ("base", "shield", "llmdr")


def run_setting(args: tuple[str, str, int, Sequence[str], str | None]) -> list[dict[str, Any]]:
    """All episodes of one instance set, for each method (runs in a worker process)."""
    policy_spec, set_name, limit, methods, data = args
    inst_set = load_instance_set(f"paper100/{set_name}", data=data)
    policy = make_policy(policy_spec)
    rows = []
    for inst in inst_set.instances[:limit]:
        for method in methods:
            r = run_episode(inst, RunConfig(method=method, policy=policy_spec, detector="rules"), policy=policy).result
            rows.append({"set": set_name, "method": method, **r.to_dict()})
    return rows


def timing(policy_spec: str, agents: int, steps: int = 200) -> dict[str, float]:
    """Milliseconds per step of observation and inference on the warehouse map."""
    policy = make_policy(policy_spec)
    inst = random_instance(warehouse_map(), agents, seed=agents, max_steps=steps)
    policy.reset(inst)
    env = Env(inst)
    obs_t = inf_t = 0.0
    has_parts = hasattr(policy, "observe") and hasattr(policy, "probs")
    for _ in range(steps):
        t0 = time.perf_counter()
        if has_parts:
            obs = policy.observe(env)  # type: ignore[attr-defined]
            t1 = time.perf_counter()
            probs = policy.probs(obs, env.step_count)  # type: ignore[attr-defined]
        else:
            t1 = t0
            probs = policy.action_probs(env)
        t2 = time.perf_counter()
        obs_t += t1 - t0
        inf_t += t2 - t1
        env.step(greedy_actions(probs))
    return {"agents": agents, "observe_ms": 1e3 * obs_t / steps, "inference_ms": 1e3 * inf_t / steps,
            "total_ms": 1e3 * (obs_t + inf_t) / steps}


def table(rows: list[dict[str, Any]], methods: Sequence[str]) -> str:
    """Markdown: one line per setting, SR and EL per method."""
    head = "| map | agents | " + " | ".join(f"{m} SR | {m} EL" for m in methods) + " |"
    out = [head, "|" + "---|" * (2 + 2 * len(methods))]
    for m in MAPS:
        for n in AGENTS:
            name = f"{m}_{n}agents"
            cells = []
            for method in methods:
                sel = [r for r in rows if r["set"] == name and r["method"] == method]
                if not sel:
                    cells += ["-", "-"]
                    continue
                cells += [f"{100 * np.mean([r['success'] for r in sel]):.0f}%", f"{np.mean([r['steps'] for r in sel]):.1f}"]
            if any(c != "-" for c in cells):
                out.append(f"| {m} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="learned", help="policy spec (default: the shipped model)")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated: base, shield, llmdr, pibt")
    ap.add_argument("--maps", default=",".join(MAPS))
    ap.add_argument("--agents", default=",".join(map(str, AGENTS)))
    ap.add_argument("--limit", type=int, default=100, help="instances per setting")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--data", default=None, help="data directory (default $LLMDR_DATA)")
    ap.add_argument("--json", type=Path, default=None, help="write every episode's result here")
    ap.add_argument("--markdown", type=Path, default=None, help="write the tables here")
    ap.add_argument("--no-timing", action="store_true", help="skip the speed measurement")
    ap.add_argument("--timing-only", action="store_true", help="only the speed measurement")
    a = ap.parse_args(argv)
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    sets = [] if a.timing_only else [f"{m}_{n}agents" for m in a.maps.split(",") for n in map(int, a.agents.split(","))]
    t0 = time.perf_counter()
    jobs = [(a.policy, s, a.limit, methods, a.data) for s in sets]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as pool:
            rows = [r for part in pool.map(run_setting, jobs) for r in part]
    else:
        rows = [r for job in jobs for r in run_setting(job)]
    wall = time.perf_counter() - t0
    text = [f"## {a.policy} on paper100 ({a.limit} instances per setting, {wall / 60:.1f} min with {a.workers} workers)", "",
            table(rows, methods)]
    if rows:
        spent = ", ".join(f"{m} {sum(r['wall_time'] for r in rows if r['method'] == m) / 60:.1f} min" for m in methods)
        text += ["", f"Episode time summed over all settings (one core): {spent}."]
    if not a.no_timing:
        text += ["", "| agents | observation ms/step | inference ms/step | total ms/step |", "|---|---|---|---|"]
        for n in (64, 256):
            t = timing(a.policy, n)
            text.append(f"| {n} | {t['observe_ms']:.3f} | {t['inference_ms']:.3f} | {t['total_ms']:.3f} |")
    report = "\n".join(text)
    print(report)
    if a.markdown:
        a.markdown.parent.mkdir(parents=True, exist_ok=True)
        a.markdown.write_text(report + "\n")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"policy": a.policy, "wall_seconds": wall, "episodes": rows}))


if __name__ == "__main__":
    main()
