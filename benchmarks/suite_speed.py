"""Time the whole ``paper100`` suite (20 sets x 100 episodes) with a policy + LLMDR (rule engine).

Each timing is a fresh ``llmdr bench`` process, as a user runs it (imports, planning and
writing the results file included), once per worker count. Then a profile of a subset,
run in this process with pyinstrument, splits the time by what the code is doing:
policy inference, environment, PIBT (resolution), detection, the LLMDR loop, instance
loading and the benchmark's own bookkeeping. A frame's time goes to the nearest
enclosing llmdr module that owns a concern (numpy called from ``pibt.py`` is PIBT time;
BFS distances called by the policy are policy time).

    python benchmarks/suite_speed.py                      # default policy, 1 and 2 workers
    python benchmarks/suite_speed.py --policy greedy --workers 2 --profile-limit 10

Needs ``$LLMDR_DATA`` (or ``--data``) and, for the profile, ``pip install pyinstrument``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

METHOD = "base+llmdr(rules)"
# (path fragment inside the llmdr package, category); the first match wins
OWNERS = (
    ("llmdr/policies.py", "policy inference"),
    ("llmdr/learned/", "policy inference"),
    ("llmdr/observations.py", "policy inference"),
    ("llmdr/env.py", "environment"),
    ("llmdr/pibt.py", "PIBT (resolution)"),
    ("llmdr/strategies.py", "PIBT (resolution)"),
    ("llmdr/joint.py", "PIBT (resolution)"),
    ("llmdr/detection.py", "detection"),
    ("llmdr/llm/", "detection"),
    ("llmdr/runner.py", "LLMDR loop (runner)"),
    ("llmdr/instance.py", "instances (load, validate, BFS)"),
    ("llmdr/grid.py", "instances (load, validate, BFS)"),
    ("llmdr/bench/", "bench (tasks, results file)"),
)
UNOWNED = "other (outside llmdr)"
# functions whose inclusive time is reported (outermost call of each only)
FOCUS = ("rollout", "action_probs", "observe", "detect", "step", "pibt_step", "joint_plan", "_lead_field",
         "distance_fields", "validate_instance", "resolve_conflicts", "append")


def default_policy() -> str:
    """``learned`` when the shipped model loads (checked in a subprocess), else ``greedy``."""
    probe = "from llmdr import make_policy; make_policy('learned')"
    ok = subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0
    return "learned" if ok else "greedy"


def freeze_sources(folder: Path) -> Path:
    """Copy the llmdr package in use to ``folder`` (others may edit the tree during the timings)."""
    import llmdr

    dst = folder / "src"
    shutil.copytree(Path(llmdr.__file__).parent, dst / "llmdr", ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def time_suite(
    suite: str, policy: str, workers: int, limit: int | None, data: str | None, src: Path | None = None,
) -> dict[str, Any]:
    """Run the suite in a fresh ``llmdr bench`` process; seconds, episodes, episodes/s and SR.

    With ``src``, that copy of the package is the one imported."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "speed.jsonl"
        cmd = [sys.executable, "-c", "from llmdr.cli import main; main()", "bench", "--instances", f"{suite}/*",
               "--methods", METHOD, "--policy", policy, "--workers", str(workers), "--out", str(out),
               "--no-progress", "--no-report"]
        cmd += ["--limit", str(limit)] if limit else []
        cmd += ["--data", data] if data else []
        env = dict(os.environ)
        if src is not None:
            env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(src), env.get("PYTHONPATH")]))
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        seconds = time.perf_counter() - t0
        if proc.returncode not in (0, 1):  # 1: some episodes errored (counted below)
            raise SystemExit(f"llmdr bench failed:\n{proc.stderr}")
        rows = [r for r in map(json.loads, out.read_text().splitlines()) if r["kind"] == "episode"]
    ok = [r for r in rows if not r.get("error")]
    return {
        "workers": workers, "seconds": seconds, "episodes": len(rows), "errors": len(rows) - len(ok),
        "episodes_per_s": len(rows) / seconds, "sr": 100.0 * sum(r["success"] for r in ok) / max(len(ok), 1),
        "episode_seconds": sum(r["wall_time"] for r in rows),
        "cpu_seconds": sum(r.get("cpu_time", 0.0) for r in rows),
    }


def owner(file_path: str | None) -> str | None:
    """The category of a frame's file, or ``None`` when it inherits its caller's."""
    path = (file_path or "").replace("\\", "/")
    for fragment, category in OWNERS:
        if fragment in path:
            return category
    return None


def split_profile(root: Any) -> tuple[dict[str, float], dict[str, float]]:
    """Self time per category (nearest owning llmdr frame) and per function, from a pyinstrument tree.

    pyinstrument keeps a frame's own time in a synthetic ``[self]`` child; it is counted
    for the parent function.
    """
    by_cat: dict[str, float] = defaultdict(float)
    by_func: dict[str, float] = defaultdict(float)
    stack = [(root, UNOWNED, "", "")]
    while stack:
        frame, inherited, parent, caller = stack.pop()
        cat = owner(frame.file_path) or inherited
        if frame.is_synthetic:
            name, caller = parent, caller
        else:
            name, caller = f"{frame.function} ({frame.file_path_short}:{frame.line_no})", parent
        own = frame.time - sum(c.time for c in frame.children)
        if own > 0:
            by_cat[cat] += own
            by_func[f"{name}  <- {caller.split(' (')[0] or '-'}"] += own
        stack.extend((c, cat, name, caller) for c in frame.children)
    return dict(by_cat), dict(by_func)


def inclusive_times(root: Any, names: tuple[str, ...] = FOCUS) -> dict[str, float]:
    """Total time inside each named function (a call nested in a call of the same name counts once)."""
    out: dict[str, float] = defaultdict(float)
    stack = [(root, frozenset())]
    while stack:
        frame, inside = stack.pop()
        fn = frame.function
        if fn in names and fn not in inside:
            out[f"{fn} ({frame.file_path_short})"] += frame.time
            inside = inside | {fn}
        stack.extend((c, inside) for c in frame.children)
    return dict(out)


def profile_subset(suite: str, policy: str, limit: int, data: str | None) -> dict[str, Any]:
    """Profile the first ``limit`` instances of each set in this process (one worker)."""
    try:
        from pyinstrument import Profiler
    except ImportError:
        return {"error": "the profile needs pyinstrument: pip install pyinstrument"}
    from llmdr.bench import config_from_flags, run_bench

    config = config_from_flags([f"{suite}/*"], METHOD, policy=policy, limit=limit, name="profile")
    with tempfile.TemporaryDirectory() as tmp:
        profiler = Profiler(interval=0.0005)
        profiler.start()
        run = run_bench(config, Path(tmp) / "profile.jsonl", workers=1, data=data)
        profiler.stop()
    root = profiler.last_session.root_frame(trim_stem=False)
    by_cat, by_func = split_profile(root)
    total = sum(by_cat.values())
    incl = inclusive_times(root)
    return {
        "episodes": run.written, "seconds": total,
        "shares": {k: v / total for k, v in sorted(by_cat.items(), key=lambda kv: -kv[1])},
        "top": [(k, v / total) for k, v in sorted(by_func.items(), key=lambda kv: -kv[1])[:15]],
        "inclusive": {k: v / total for k, v in sorted(incl.items(), key=lambda kv: -kv[1])},
    }


def print_report(suite: str, policy: str, timings: list[dict[str, Any]], prof: dict[str, Any] | None) -> None:
    print(f"{suite} suite, policy {policy} + LLMDR (rule engine)")
    print(f"{'workers':>7} {'episodes':>8} {'seconds':>8} {'episodes/s':>10} {'SR':>7} {'errors':>6} "
          f"{'episode wall s':>14} {'episode CPU s':>13}")
    for t in timings:
        print(f"{t['workers']:>7} {t['episodes']:>8} {t['seconds']:>8.1f} {t['episodes_per_s']:>10.2f} {t['sr']:>6.1f}% "
              f"{t['errors']:>6} {t['episode_seconds']:>14.1f} {t['cpu_seconds']:>13.1f}")
    print("(episode wall/CPU s: summed over episodes; CPU well below wall means the cores were shared)")
    if prof is None:
        return
    if "error" in prof:
        print(prof["error"])
        return
    print(f"\nprofile: {prof['episodes']} episodes in this process, {prof['seconds']:.1f} s sampled (pyinstrument)")
    for cat, share in prof["shares"].items():
        print(f"  {cat:<30} {100 * share:5.1f}%")
    print("inclusive time of the main steps:")
    for name, share in prof["inclusive"].items():
        print(f"  {100 * share:5.1f}%  {name}")
    print("top functions by self time (<- caller):")
    for name, share in prof["top"]:
        print(f"  {100 * share:5.1f}%  {name}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="paper100", help="suite folder in the data directory")
    parser.add_argument("--policy", default=None, help="policy spec (default: learned if it loads, else greedy)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to time")
    parser.add_argument("--limit", type=int, default=None, help="time only the first N instances of each set")
    parser.add_argument("--profile-limit", type=int, default=20, help="instances per set in the profile (0: none)")
    parser.add_argument("--data", default=None, help="data directory (default $LLMDR_DATA)")
    parser.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    parser.add_argument("--freeze", action=argparse.BooleanOptionalAction, default=True,
                        help="time a frozen copy of the package (the same code for every worker count)")
    args = parser.parse_args(argv)
    policy = args.policy or default_policy()
    timings = []
    frozen = tempfile.TemporaryDirectory()
    src = freeze_sources(Path(frozen.name)) if args.freeze else None
    for w in args.workers:
        timings.append(time_suite(args.suite, policy, w, args.limit, args.data, src))
        t = timings[-1]
        print(f"[{w} worker(s): {t['episodes']} episodes in {t['seconds']:.1f} s]", file=sys.stderr, flush=True)
    prof = profile_subset(args.suite, policy, args.profile_limit, args.data) if args.profile_limit else None
    print_report(args.suite, policy, timings, prof)
    if args.json:
        Path(args.json).write_text(json.dumps({"policy": policy, "timings": timings, "profile": prof}, indent=1))


if __name__ == "__main__":
    main()
