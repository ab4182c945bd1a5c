"""Running benchmarks: the CLI end to end, SIGKILL and resume, episodes that raise, Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from bench_helpers import tiny_sets
from llmdr.bench import config_from_flags, read_results, run_bench
from llmdr.cli import app

HELPERS = str(Path(__file__).resolve().parent)


def _episodes(path: Path) -> list[dict]:
    return [r for r in map(json.loads, path.read_text().splitlines()) if r["kind"] == "episode"]


def test_tiny_config_end_to_end(tmp_path: Path) -> None:
    a, b = tiny_sets(tmp_path)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(
        f"name: tiny\ntitle: Tiny\nsets: [{a}, {b}]\npolicy: 'greedy:noise=0.3'\n"
        "methods: [base, 'base+llmdr(rules)']\n"
    )
    out = tmp_path / "out.jsonl"
    t0 = time.perf_counter()
    res = CliRunner().invoke(app, ["bench", str(cfg), "--out", str(out), "--workers", "2", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert time.perf_counter() - t0 < 30
    rows = _episodes(out)
    assert len(rows) == 2 * 3 * 2 and not any(r["error"] for r in rows)
    assert {r["method"] for r in rows} == {"base", "base+llmdr(rules)"}
    assert "| Map | Agents | LB | base EL | base SR | base ISR |" in res.output
    again = CliRunner().invoke(app, ["bench", str(cfg), "--out", str(out), "--workers", "2", "--no-progress"])
    assert again.exit_code == 0 and "0 rows written" in again.output
    rep = CliRunner().invoke(app, ["report", str(out), "--format", "latex", "--out-dir", str(tmp_path / "rep"),
                                   "--no-plots"])
    assert rep.exit_code == 0, rep.output
    assert r"\begin{tabular}" in rep.output
    assert {p.name for p in (tmp_path / "rep").iterdir()} == {"results.md", "results.csv", "results.tex"}


def test_sigkill_then_resume_completes_without_duplicates(tmp_path: Path) -> None:
    sets = [str(p) for p in tiny_sets(tmp_path, count=10)]
    out = tmp_path / "killed.jsonl"
    cmd = [sys.executable, "-c", "from llmdr.cli import main; main()", "bench", "--instances", *sets,
           "--methods", "base,base+llmdr(rules)", "--policy", "python:bench_helpers:slow",
           "--out", str(out), "--workers", "2", "--no-progress", "--no-report"]
    env = {**os.environ, "PYTHONPATH": HELPERS + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and len(_episodes(out)) >= 4:
                break
            time.sleep(0.01)
        assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read().decode()}"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    partial = len(_episodes(out))
    assert 4 <= partial < 40
    with out.open("a") as fh:  # as if killed in the middle of a write
        fh.write('{"kind":"episode","key":"torn')
    done = subprocess.run(cmd, env=env, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    keys = Counter(r["key"] for r in _episodes(out))
    assert len(keys) == 40 and max(keys.values()) == 1
    assert f"{partial} of 40 rows already" in done.stderr.decode().replace("\n", " ")


@pytest.mark.parametrize("workers", [1, 2])
def test_an_episode_that_raises_is_recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int) -> None:
    monkeypatch.syspath_prepend(HELPERS)
    sets = [str(p) for p in tiny_sets(tmp_path)]
    cfg = config_from_flags(sets, "base,base+llmdr(rules)", policy="python:bench_helpers:failing")
    out = tmp_path / "err.jsonl"
    run = run_bench(cfg, out, workers=workers)
    rows = _episodes(out)
    assert run.written == len(rows) == 12 and run.errors == 4
    bad = [r for r in rows if r["error"]]
    assert {r["instance"] for r in bad} == {1}
    assert all("RuntimeError: boom on" in r["error"] and r["traceback"] for r in bad)
    assert all(r["success"] is True or r["success"] is False for r in rows)
    from llmdr.bench import summarize, to_markdown

    summary = summarize(read_results(out))
    assert all(c.n == 2 and c.errors == 1 for row in summary.rows for c in row.cells.values())
    assert "2 episode(s) raised and are left out" in to_markdown(summary)


def test_ray_backend_matches_the_pool(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'llmdr[ray]'); the Ray backend is untested")
    sets = [str(p) for p in tiny_sets(tmp_path, count=2)]
    cfg = config_from_flags(sets, "base,base+llmdr(rules)", policy="greedy:noise=0.3")
    local, remote = tmp_path / "inline.jsonl", tmp_path / "ray.jsonl"
    run_bench(cfg, local, workers=1)
    run = run_bench(cfg, remote, workers=2, ray_address="local")
    assert run.written == 8 and run.errors == 0
    key = lambda r: (r["key"], r["success"], r["steps"], r["sum_of_costs"])  # noqa: E731
    assert sorted(map(key, _episodes(local))) == sorted(map(key, _episodes(remote)))
    assert {r["pid"] for r in _episodes(remote)} != {os.getpid()}


def test_trajectories_are_saved_and_valid(tmp_path: Path) -> None:
    from llmdr import validate_trajectory_file

    sets = [str(tiny_sets(tmp_path, count=2)[0])]
    cfg = config_from_flags(sets, "base+llmdr(rules),pibt", policy="greedy:noise=0.3")
    out = tmp_path / "t.jsonl"
    run_bench(cfg, out, workers=1, trajectory_dir=tmp_path / "traj")
    rows = _episodes(out)
    assert len(rows) == 4 and all(r["trajectory"] for r in rows)
    for r in rows:
        doc = validate_trajectory_file(r["trajectory"])
        assert doc["steps"] == r["steps"] and doc["success"] == r["success"]
