"""Train, export, card and evaluate llmdr's own weights for the five team architectures (issue 13).

Usage::

    python benchmarks/train_all.py --dry-run                 # print the exact commands, run nothing
    python benchmarks/train_all.py                           # all five: ~45 min of training each, then paper100
    python benchmarks/train_all.py --archs dhc,eph --workers 2
    python benchmarks/train_all.py --precision-only --random-weights   # size / agreement of float16 and int8 now
    python benchmarks/train_all.py --speed                   # ms per rollout step and per gradient step, each network

For each architecture it runs ``llmdr train --arch ARCH --ship`` (imitation of PIBT, DAgger rounds,
validation, checkpoints; ``--time-budget`` seconds, within about an hour of CPU with the export),
which writes ``runs/train-ARCH/best.onnx``, its ``--precision`` copy and the model card, and installs
them as ``llmdr/data/ARCH.onnx`` and ``llmdr/data/ARCH_MODEL_CARD.md``; then ``llmdr bench`` runs
``--policy ARCH`` alone and with LLMDR (rules) on the ``paper100`` sets and the table is written into
the installed card (its section ``paper100, alone / +LLMDR (rules)``, replaced on a re-run). A run that stopped is resumed by running the same command again (``--resume``
is passed when ``runs/train-ARCH/checkpoint.pt`` exists). The benchmark sets are read from ``$LLMDR_DATA``.

``--precision-only`` prints, for each architecture, the ONNX size in float32, float16 and int8 and
the share of (agent, step) argmax actions that float16 and int8 keep equal to float32 along seeded
episodes of ``paper300/warehouse_16agents`` (``--episodes``, ``--steps``): of the trained model in
``runs/train-ARCH/best.onnx``, or with ``--random-weights`` of seeded random weights at the published sizes.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

ARCHS = ("dhc", "dcc", "primal", "sacha", "eph")
METHODS = "base,base+llmdr(rules)"


def train_args(arch: str, runs: Path, budget: float, precision: str) -> list[str]:
    """``llmdr train`` arguments for ``arch``: :func:`~llmdr.learned.team_onnx.train_command` (the command the
    missing-weights error names), in ``runs``, with the budget and precision (``--resume`` when a checkpoint is there)."""
    from llmdr.learned.team_onnx import train_command

    args = shlex.split(train_command(arch))[1:]
    out = runs / f"train-{arch}"
    args[args.index("--out") + 1] = str(out)
    args += ["--time-budget", str(budget), "--precision", precision, "--no-progress"]
    return args + (["--resume"] if (out / "checkpoint.pt").is_file() else [])


def speed_rows(archs: Sequence[str], agents: int, steps: int) -> list[str]:
    """Markdown rows: ms per rollout step and per gradient step (a chunk of ``steps`` steps) of each network at
    the published sizes (SACHA also at width 64, as trained here), one torch thread."""
    import numpy as np
    import torch

    from llmdr import Env, random_instance, random_map
    from llmdr.learned.team_export import StepModule, build_team_net, step_policy

    torch.set_num_threads(1)
    inst = random_instance(random_map(40, 40, 0.15, seed=0), agents, seed=0, max_steps=256)
    rows = [f"| network | rollout ms/step ({agents} agents) | gradient step ms ({steps}-step chunk) |", "|---|---|---|"]
    for arch, width in [(a, None) for a in archs] + ([("sacha", 64)] if "sacha" in archs else []):
        torch.manual_seed(0)
        net = build_team_net(arch, width)
        policy, step, env = step_policy(net, arch), StepModule(net), Env(inst)
        policy.reset(inst)
        feeds, t0 = [], time.perf_counter()
        for _ in range(steps):
            env.step(np.argmax(policy.action_probs(env), axis=1))
            feeds.append(policy.last_feed)
        roll = (time.perf_counter() - t0) / steps
        t0 = time.perf_counter()
        state = policy.zeros(agents)
        scores = []
        tensors = tuple(torch.from_numpy(s) for s in state)
        for feed in feeds:
            out = step(*(torch.from_numpy(feed[n]) for n in policy.arch.inputs), *tensors)
            scores.append(out[0])
            tensors = tuple(out[1:])
        torch.cat(scores).logsumexp(1).mean().backward()
        rows.append(f"| {arch}{f' (width {width})' if width else ''} | {roll * 1000:.0f} | {(time.perf_counter() - t0) * 1000:.0f} |")
        print(rows[-1], flush=True)
    return rows


def bench_args(arch: str, results: Path, workers: int, limit: int | None) -> list[str]:
    """``llmdr bench`` arguments: ``--policy ARCH`` alone and with LLMDR on the paper100 sets (four maps, 4-64 agents)."""
    args = ["bench", "--instances", "paper100/*", "--methods", METHODS, "--policy", arch, "--workers", str(workers),
            "--out", str(results / f"{arch}-paper100.jsonl"), "--no-progress"]
    return args + (["--limit", str(limit)] if limit else [])


def show(args: list[str]) -> str:
    return "llmdr " + " ".join(shlex.quote(a) for a in args)


def run(args: list[str], dry: bool) -> str:
    """Run ``llmdr ARGS`` (this interpreter), echoing the command; returns its stdout."""
    print(f"$ {show(args)}", flush=True)
    if dry:
        return ""
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "llmdr", *args], capture_output=True, text=True)
    sys.stdout.write(done.stdout)
    sys.stderr.write(done.stderr)
    print(f"({time.monotonic() - t0:.0f} s wall)", flush=True)
    if done.returncode != 0:
        raise SystemExit(f"failed ({done.returncode}): {show(args)}")
    return done.stdout


CARD_SECTION = "## paper100, alone / +LLMDR (rules)"


def card_with_section(card: str, title: str, body: str) -> str:
    """``card`` with its section ``title`` (up to the next ``## `` heading) replaced by ``body``, or ``body`` appended."""
    section = f"{title}\n\n{body.strip()}\n"
    start = card.find(f"\n{title}")
    if start < 0:
        return card.rstrip("\n") + "\n\n" + section
    end = card.find("\n## ", start + len(title) + 1)
    return card[: start + 1] + section + (card[end:] if end >= 0 else "")


def append_table(arch: str, table: str, command: str) -> None:
    """Put the paper100 table in the installed card of ``arch`` (replacing an earlier one)."""
    from llmdr.learned.team_onnx import shipped_team_path

    card = shipped_team_path(arch).with_name(f"{arch}_MODEL_CARD.md")
    if card.is_file():
        body = (f"The installed weights alone (`base`) and with LLMDR (rule detector, DWL 4, EPL 16), measured with\n\n"
                f"```\n{command}\n```\n\n{table.strip()}")
        card.write_text(card_with_section(card.read_text(), CARD_SECTION, body))


def precision_rows(archs: Sequence[str], runs: Path, random_weights: bool, episodes: int, steps: int) -> list[str]:
    """Markdown rows: size in float32 / float16 / int8 and the argmax agreement of float16 and int8 with float32."""
    from llmdr import load_instance_set
    from llmdr.learned.team_export import build_team_net, convert_precision, export_team_onnx
    from llmdr.learned.team_onnx import action_agreement, load_team_onnx

    insts = [replace(i, max_steps=min(i.max_steps, steps)) for i in load_instance_set("paper300/warehouse_16agents").instances[:episodes]]
    rows = ["| architecture | weights | float32 MB | float16 MB | int8 MB | float16 agreement | int8 agreement |", "|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for arch in archs:
            if random_weights:
                import torch

                torch.manual_seed(0)
                full = export_team_onnx(build_team_net(arch), Path(tmp) / f"{arch}.onnx")
            else:
                full = runs / f"train-{arch}" / "best.onnx"
                if not full.is_file():
                    print(f"{arch}: {full} is missing (train it first)")
                    continue
            sizes, agree = [full.stat().st_size], []
            for precision in ("float16", "int8"):
                other = convert_precision(full, Path(tmp) / f"{arch}.{precision}.onnx", precision)
                sizes.append(other.stat().st_size)
                agree.append(action_agreement(load_team_onnx(full), load_team_onnx(other), insts))
            rows.append(f"| {arch} | {'random (seed 0)' if random_weights else 'trained'} | "
                        + " | ".join(f"{s / 1e6:.2f}" for s in sizes) + " | " + " | ".join(f"{a:.2%}" for a in agree) + " |")
            print(rows[-1], flush=True)
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--archs", default=",".join(ARCHS), help="comma-separated, from " + ",".join(ARCHS))
    ap.add_argument("--time-budget", type=float, default=2700.0, help="training seconds per architecture")
    ap.add_argument("--precision", default="float16", choices=("float32", "float16", "int8"), help="shipped weights")
    ap.add_argument("--workers", type=int, default=2, help="bench worker processes")
    ap.add_argument("--limit", type=int, default=None, help="first N instances of each paper100 set")
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="training folders go here (runs/train-ARCH)")
    ap.add_argument("--results", type=Path, default=Path("results/train_all"), help="bench results go here")
    ap.add_argument("--skip-train", action="store_true", help="only evaluate the installed weights")
    ap.add_argument("--skip-eval", action="store_true", help="only train, export and install")
    ap.add_argument("--dry-run", action="store_true", help="print the commands only")
    ap.add_argument("--precision-only", action="store_true", help="measure float16 / int8 size and agreement, nothing else")
    ap.add_argument("--random-weights", action="store_true", help="with --precision-only: seeded random weights, published sizes")
    ap.add_argument("--episodes", type=int, default=3, help="with --precision-only: episodes of paper300/warehouse_16agents")
    ap.add_argument("--steps", type=int, default=64, help="with --precision-only: steps per episode at most")
    ap.add_argument("--speed", action="store_true", help="print each network's rollout and gradient-step cost, nothing else")
    a = ap.parse_args(argv)
    archs = [x.strip() for x in a.archs.split(",") if x.strip()]
    unknown = sorted(set(archs) - set(ARCHS))
    if unknown:
        ap.error(f"unknown architectures {unknown}; known: {', '.join(ARCHS)}")
    if a.speed:
        print("\n".join(speed_rows(archs, 32, 8)))
        return
    if a.precision_only:
        print("\n".join(precision_rows(archs, a.runs, a.random_weights, a.episodes, a.steps)))
        return
    a.results.mkdir(parents=True, exist_ok=True)
    for arch in archs:
        if not a.skip_train:
            run(train_args(arch, a.runs, a.time_budget, a.precision), a.dry_run)
        if not a.skip_eval:
            args = bench_args(arch, a.results, a.workers, a.limit)
            table = run(args, a.dry_run)
            if table:
                append_table(arch, table, show(args))


if __name__ == "__main__":
    main()
