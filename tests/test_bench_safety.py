"""A bench that is safe to run, kill and resume: the results-file lock, workers that die with
their parent, the exit status, malformed rows, and settings checked before the first episode."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from bench_helpers import tiny_sets
from llmdr.bench import (
    BenchConfigError,
    MalformedRowWarning,
    ResultsLock,
    ResultsLockedError,
    config_from_dict,
    config_from_flags,
    read_results,
    run_bench,
)
from llmdr.bench.store import lock_path
from llmdr.cli import app
from llmdr.outputs import OutputPathError

HELPERS = str(Path(__file__).resolve().parent)
ENV = {**os.environ, "PYTHONPATH": HELPERS + os.pathsep + os.environ.get("PYTHONPATH", "")}
CLI = [sys.executable, "-c", "from llmdr.cli import main; main()"]


def _flat(text: str) -> str:
    """``text`` with line wrapping undone (rich wraps at the console width)."""
    return " ".join(text.split())


def _episodes(path: Path) -> int:
    if not path.exists():
        return 0
    return sum('"kind":"episode"' in line for line in path.read_text().splitlines())


def _wait_for(check: Callable[[], bool], proc: subprocess.Popen[bytes], seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while not check():
        assert proc.poll() is None, f"the run ended early: {proc.stderr.read().decode() if proc.stderr else ''}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _slow_bench(tmp_path: Path, out: Path, workers: int, count: int) -> subprocess.Popen[bytes]:
    """``llmdr bench`` in a subprocess on ``count`` x 2 instances, 50 ms per episode."""
    sets = [str(p) for p in tiny_sets(tmp_path, count=count)]
    cmd = [*CLI, "bench", "--instances", *sets, "--methods", "base,base+llmdr(rules)",
           "--policy", "python:bench_helpers:slow", "--out", str(out), "--workers", str(workers),
           "--no-progress", "--no-report"]
    return subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _children(pid: int) -> list[int]:
    """The live child processes of ``pid``, read from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting to be reaped does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_gone(pids: list[int], seconds: float) -> list[int]:
    """The pids still alive after waiting up to ``seconds`` for them to end."""
    deadline = time.monotonic() + seconds
    while any(map(_alive, pids)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


def _kill(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


# -- one run per results file ----------------------------------------------------------------
def test_a_second_run_on_the_same_file_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "locked.jsonl"
    first = _slow_bench(tmp_path, out, workers=1, count=40)
    try:
        _wait_for(lambda: _episodes(out) >= 1, first)
        second = subprocess.run([*CLI, "bench", "--instances", str(tmp_path / "tiny_3agents.json"), "--methods",
                                 "base", "--policy", "greedy", "--out", str(out), "--no-progress", "--no-report"],
                                env=ENV, capture_output=True, timeout=60)
        assert first.poll() is None, "the first run ended before the second one was refused"
        err = _flat(second.stderr.decode())
        assert second.returncode == 2, err
        assert f"error: {out} is being written by another llmdr bench (pid {first.pid})" in err
        rows = _episodes(out)
        first.send_signal(signal.SIGKILL)
        first.wait(10)
    finally:
        _kill([first.pid])
    assert _episodes(out) >= rows  # the refused run wrote nothing of its own
    assert lock_path(out).exists()  # left by the killed run, but unlocked by the kernel
    with ResultsLock(out) as lock:
        assert lock.path.read_text() == f"{os.getpid()}\n"
    assert not lock_path(out).exists()


def test_the_lock_is_exclusive_within_a_process_too(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    with ResultsLock(out):
        with pytest.raises(ResultsLockedError, match=rf"pid {os.getpid()}\)"):
            ResultsLock(out).acquire()
        cfg = config_from_flags([str(tiny_sets(tmp_path, count=1)[0])], "base", policy="greedy")
        with pytest.raises(ResultsLockedError):
            run_bench(cfg, out, workers=1)
    assert run_bench(cfg, out, workers=1).written == 1


# -- no orphans ----------------------------------------------------------------------------------
def test_pool_workers_die_when_the_parent_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "orphans.jsonl"
    parent = _slow_bench(tmp_path, out, workers=2, count=40)
    workers: list[int] = []
    try:
        _wait_for(lambda: _episodes(out) >= 4 and len(_children(parent.pid)) >= 2, parent)
        workers = _children(parent.pid)
        os.kill(parent.pid, signal.SIGKILL)  # the parent only, not its process group
        parent.wait(10)
        assert _wait_gone(workers, 5) == []
    finally:
        _kill([parent.pid, *workers])
    with ResultsLock(out):  # no surviving worker holds the inherited lock
        pass


def test_the_fallback_watcher_kills_a_worker_whose_parent_died(tmp_path: Path) -> None:
    script = (
        "import os, sys, time\n"
        "from llmdr.bench import execute\n"
        "parent = os.getpid()\n"
        "child = os.fork()\n"
        "if child == 0:\n"
        "    execute._set_parent_death_signal = lambda: False\n"
        "    execute.die_with_parent(parent)\n"
        "    time.sleep(60)\n"
        "    os._exit(0)\n"
        "print(child, flush=True)\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
    child = 0
    try:
        assert proc.stdout is not None
        child = int(proc.stdout.readline())
        time.sleep(0.3)  # the watcher thread is running
        assert _alive(child)
        proc.kill()
        proc.wait(10)
        assert _wait_gone([child], 3) == []
    finally:
        _kill([p for p in (proc.pid, child) if p])


# -- exit status ---------------------------------------------------------------------------------
def test_exit_status_1_and_a_summary_when_episodes_raise(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(HELPERS)
    sets = [str(p) for p in tiny_sets(tmp_path, count=2)]
    out = tmp_path / "err.jsonl"
    args = ["bench", "--instances", *sets, "--methods", "base,base+llmdr(rules)", "--policy",
            "python:bench_helpers:failing", "--out", str(out), "--workers", "1", "--no-progress", "--no-report"]
    res = CliRunner().invoke(app, args)
    text = _flat(res.output)
    assert res.exit_code == 1, text
    assert "error: 4 episode row(s) of this run raised; the table leaves them out" in text
    assert f"{Path(sets[0]).with_suffix('')} #1 base seed 0: " in text and "boom on tiny_3agents#1" in text
    again = CliRunner().invoke(app, args)
    text = _flat(again.output)
    assert again.exit_code == 1 and "0 rows written" in text
    assert "4 row(s) hold an error from an earlier run (--retry-errors runs them again)" in text


def test_a_complete_run_exits_0_and_bad_settings_exit_2(tmp_path: Path) -> None:
    sets = [str(tiny_sets(tmp_path, count=1)[0])]
    base = ["bench", "--instances", *sets, "--methods", "base", "--policy", "greedy", "--no-progress", "--no-report"]
    ok = CliRunner().invoke(app, [*base, "--out", str(tmp_path / "ok.jsonl")])
    assert ok.exit_code == 0, ok.output
    (tmp_path / "d.jsonl").mkdir()
    cases = {
        "--workers 0": (["--workers", "0", "--out", str(tmp_path / "w.jsonl")], "Invalid value for '--workers'"),
        "duplicate seed": (["--seed", "1", "--seed", "1", "--out", str(tmp_path / "s.jsonl")],
                           "--seed lists 1 more than once"),
        "a directory": (["--out", str(tmp_path / "d.jsonl")], "d.jsonl is a directory; give a file name"),
        "suffix": (["--out", str(tmp_path / "r.csv")], "unsupported suffix '.csv'; use one of .jsonl"),
        "under a file": (["--out", str(tmp_path / "ok.jsonl" / "r.jsonl")], "is not a directory"),
    }
    for name, (extra, message) in cases.items():
        res = CliRunner().invoke(app, [*base, *extra])
        assert res.exit_code == 2 and message in _flat(res.output), (name, res.output)
    written = sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".jsonl", ".lock", ".csv"))
    assert written == ["d.jsonl", "ok.jsonl"]


def test_run_bench_checks_workers_and_the_trajectory_folder(tmp_path: Path) -> None:
    cfg = config_from_flags([str(tiny_sets(tmp_path, count=1)[0])], "base", policy="greedy")
    with pytest.raises(BenchConfigError, match="workers must be >= 1, got 0"):
        run_bench(cfg, tmp_path / "r.jsonl", workers=0)
    (tmp_path / "traj").write_text("")
    with pytest.raises(OutputPathError, match="trajectory folder"):
        run_bench(cfg, tmp_path / "r.jsonl", workers=1, trajectory_dir=tmp_path / "traj")
    assert not (tmp_path / "r.jsonl").exists()


# -- seeds ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("seeds", "message"), [
    ([], "seeds is empty"),
    ([0, 1, 0], "seeds lists 0 more than once"),
    ([True], "must be integers, got True (bool)"),
    ([1.0], "must be integers, got 1.0 (float)"),
    (["3"], "must be integers, got '3' (str)"),
    ("3", "must be integers, got '3' (str)"),
])
def test_bad_seeds_are_refused_before_the_run(seeds: object, message: str) -> None:
    with pytest.raises(BenchConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        config_from_dict({"sets": ["a"], "methods": ["base"], "seeds": seeds})


def test_seeds_from_flags_and_code_are_checked_too() -> None:
    assert config_from_flags(["a"], "base", seeds=[3, 1]).seeds == (3, 1)
    assert config_from_flags(["a"], "base").seeds == (0,)
    with pytest.raises(BenchConfigError, match="--seed is empty"):
        config_from_flags(["a"], "base", seeds=[])
    with pytest.raises(BenchConfigError, match="seeds lists 2 more than once"):
        config_from_flags(["a"], "base").with_overrides(seeds=(2, 2))
    with pytest.raises(BenchConfigError, match=r"detection_window lists 4 more than once"):
        config_from_dict({"sets": ["a"], "methods": [{"spec": "base+llmdr", "detection_window": [4, 4]}]})


# -- reading a results file ----------------------------------------------------------------------
def _good_row(key: str) -> str:
    return json.dumps({"kind": "episode", "key": key, "set": "s", "method": "base", "instance": 0,
                       "success": True, "steps": 7})


def test_malformed_rows_are_skipped_with_the_line_number(tmp_path: Path) -> None:
    p = tmp_path / "r.jsonl"
    lines = [_good_row("a"), "{not json", "[1, 2]", '{"kind": "episode", "set": "s"}', "", '{"kind": "other"}',
             _good_row("b")]
    p.write_text("\n".join(lines) + "\n")
    seen: list[str] = []
    assert [r["key"] for r in read_results(p, seen.append).episodes] == ["a", "b"]
    assert seen == [
        f"{p}:2: not JSON (Expecting property name enclosed in double quotes at column 2); skipped",
        f"{p}:3: not a row (a JSON list, expected an object); skipped",
        f"{p}:4: episode row with a missing or malformed 'key' (None); skipped",
        f"{p}:6: unknown row kind 'other' (expected 'bench' or 'episode'); skipped",
    ]
    with pytest.warns(MalformedRowWarning) as caught:
        read_results(p)
    assert [str(w.message) for w in caught] == seen


def test_report_warns_about_a_malformed_row_and_goes_on(tmp_path: Path) -> None:
    sets = [str(tiny_sets(tmp_path, count=2)[0])]
    out = tmp_path / "r.jsonl"
    run_bench(config_from_flags(sets, "base", policy="greedy"), out, workers=1)
    with out.open("a") as fh:
        fh.write('{"kind": "episode", "key": 3}\n')
    res = CliRunner().invoke(app, ["report", str(out), "--format", "csv"])
    assert res.exit_code == 0, res.output
    assert f"warning: {out}:4: episode row with a missing or malformed 'key' (3); skipped" in _flat(res.output)
    assert "tiny,3," in res.output


def test_report_checks_out_dir_before_reading(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    out.write_text(_good_row("a") + "\n")
    res = CliRunner().invoke(app, ["report", str(out), "--out-dir", str(out)])
    assert res.exit_code == 2 and f"--out-dir {out} is a file; give a folder" in _flat(res.output)
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "results.csv").mkdir()
    res = CliRunner().invoke(app, ["report", str(out), "--out-dir", str(tmp_path / "rep")])
    assert res.exit_code == 2 and "results.csv is a directory" in _flat(res.output)
    assert "| Map |" not in res.output  # refused before any table was printed
