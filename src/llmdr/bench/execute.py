"""Run a benchmark: plan it, skip what the results file already holds, run the rest in
parallel, append every finished episode at once.

Backends: in this process (``workers=1``), a local process pool (``workers > 1``,
default: the usable cores) or Ray (``ray_address``; see :mod:`llmdr.bench.ray_backend`).
The pool forks where the platform allows it, so policies and detectors registered in
this process (plugins, tests) exist in the workers too; the workers are started before
anything else (a progress bar's thread) runs. A pool worker dies with the process that
started it, even when that one is killed with SIGKILL (see :func:`die_with_parent`).

Before the first episode the results path is checked (a ``.jsonl`` file that can be
written) and locked for the whole run (:class:`~llmdr.bench.store.ResultsLock`), so a
second run on the same file stops at once instead of interleaving rows.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from llmdr.bench.config import BenchConfig, BenchConfigError, is_generated, parse_generated
from llmdr.bench.plan import Plan, plan_tasks
from llmdr.bench.preflight import check_policies, resolve_detectors
from llmdr.bench.store import OnWarning, ResultsLock, ResultsWriter, close_inherited_locks, read_results
from llmdr.bench.tasks import Task, episode_key, run_task, write_generated_set
from llmdr.outputs import check_output_path

Row = dict[str, Any]
RowCallback = Callable[[Row], None]
IN_FLIGHT_PER_WORKER = 4
RESULTS_SUFFIXES = (".jsonl",)
FAILURES_KEPT = 5  # error rows a BenchRun keeps for its summary
PARENT_POLL_S = 0.5  # the fall-back watcher's interval
_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def make_plan(
    config: BenchConfig, data: str | Path | None = None, trajectory_dir: str | Path | None = None,
) -> Plan:
    """Check the policies and detectors (falling back where a method says so) and list the tasks.

    A generated set is written to its cache file first (see :mod:`llmdr.bench.tasks`); in the
    plan its id is its spec, and its :class:`~llmdr.bench.tasks.SetRef` carries the spec.
    """
    check_policies(config)
    run_config, choices = resolve_detectors(config)
    files = generated_files(run_config, data)
    on_files = replace(run_config, sets=tuple(files.get(s, s) for s in run_config.sets))
    plan = plan_tasks(config, on_files, choices, data, str(trajectory_dir) if trajectory_dir else None)
    return replace(_generated_named(plan, {v: k for k, v in files.items()}), run_config=run_config)


def generated_files(config: BenchConfig, data: str | Path | None) -> dict[str, str]:
    """The set file of each generated set of ``config`` (the first ``limit`` instances), by spec."""
    out = {}
    for spec in config.sets:
        if is_generated(spec):
            gs = parse_generated(spec)
            out[spec] = str(write_generated_set(gs, config.limit or gs.instances, data).resolve())
    return out


def _generated_named(plan: Plan, specs: dict[str, str]) -> Plan:
    """``plan`` with each generated set (path -> spec in ``specs``) named by its spec, episode keys included."""
    if not specs:
        return plan
    sets = {s.path: replace(s, id=specs[s.path], generate=specs[s.path]) if s.path in specs else s for s in plan.sets}
    tasks = tuple(
        replace(t, set=sets[t.set.path], columns=tuple(
            replace(c, key=episode_key(sets[t.set.path].id, t.index, c.label, t.config)) for c in t.columns))
        for t in plan.tasks
    )
    return replace(plan, sets=tuple(sets.values()), tasks=tasks)


def pending_tasks(plan: Plan, done: set[str]) -> list[Task]:
    """The tasks with a column whose row is not in ``done``, each narrowed to those columns."""
    out = []
    for task in plan.tasks:
        cols = tuple(c for c in task.columns if c.key not in done)
        if cols:
            out.append(task if len(cols) == len(task.columns) else replace(task, columns=cols))
    return out


def run_inline(tasks: Sequence[Task]) -> Iterator[list[Row]]:
    """Each task's rows, one task after another in this process."""
    for task in tasks:
        yield run_task(task)


def _pool_context() -> Any:
    return mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context("spawn")


def die_with_parent(parent: int) -> None:
    """Make this (worker) process end when process ``parent`` ends, however it ends.

    On Linux the kernel sends SIGKILL when the parent dies (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere a daemon thread polls :func:`os.getppid` every ``PARENT_POLL_S`` seconds.
    Also closes the results-file lock inherited through ``fork``.

    Args:
        parent: the pid of the process that started the pool.
    """
    close_inherited_locks()
    if not _set_parent_death_signal():
        threading.Thread(target=watch_parent, args=(parent,), name="llmdr-parent-watch", daemon=True).start()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def _set_parent_death_signal() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; ``False`` where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def watch_parent(parent: int, interval: float = PARENT_POLL_S) -> None:
    """Block until this process's parent is no longer ``parent``, then SIGKILL this process."""
    while os.getppid() == parent:
        time.sleep(interval)
    os.kill(os.getpid(), signal.SIGKILL)


def run_pool(tasks: Sequence[Task], workers: int) -> Iterator[list[Row]]:
    """Each task's rows as it finishes, from a pool of ``workers`` processes.

    At most ``IN_FLIGHT_PER_WORKER * workers`` tasks are queued at a time, so an
    interrupted run has little to throw away.
    """
    todo = iter(tasks)
    limit = IN_FLIGHT_PER_WORKER * workers
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=_pool_context(), initializer=die_with_parent, initargs=(os.getpid(),),
    )
    try:
        running: set[Future[list[Row]]] = set()
        for task in todo:
            running.add(pool.submit(run_task, task))
            if len(running) >= limit:
                break
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                yield fut.result()
                nxt = next(todo, None)
                if nxt is not None:
                    running.add(pool.submit(run_task, nxt))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@dataclass(frozen=True)
class BenchRun:
    """What :func:`run_bench` did.

    Attributes:
        plan: the plan.
        out: the results file.
        total: rows the plan holds.
        skipped: rows already in the file at the start.
        written: rows written by this run.
        errors: rows written with an error.
        seconds: wall time of the episodes (after planning).
        episodes: episodes run (a shared run counts once).
        earlier_errors: skipped rows that hold an error from an earlier run (not retried).
        failures: the first ``FAILURES_KEPT`` error rows, this run's first, then earlier ones.
    """

    plan: Plan
    out: Path
    total: int
    skipped: int
    written: int
    errors: int
    seconds: float
    episodes: int
    earlier_errors: int = 0
    failures: tuple[Row, ...] = ()

    @property
    def complete(self) -> bool:
        """Whether every row of the plan is in the file without an error."""
        return not (self.errors or self.earlier_errors)


def run_bench(
    config: BenchConfig,
    out: str | Path,
    workers: int | None = None,
    ray_address: str | None = None,
    data: str | Path | None = None,
    trajectory_dir: str | Path | None = None,
    retry_errors: bool = False,
    on_start: Callable[[Plan, int], None] | None = None,
    on_row: RowCallback | None = None,
    plan: Plan | None = None,
    on_warning: OnWarning | None = None,
) -> BenchRun:
    """Run (or resume) a benchmark, appending one row per finished episode to ``out``.

    Args:
        config: the benchmark.
        out: the JSONL results file; rows already there are not run again. It is locked for
            the whole run (``OUT.lock`` beside it).
        workers: processes, >= 1 (default: the usable cores; 1 runs in this process).
        ray_address: run on Ray instead: ``local`` starts a local instance, ``auto`` or
            ``HOST:PORT`` joins a cluster (workers then need the data at the same path).
        data: the data directory (default ``$LLMDR_DATA``).
        trajectory_dir: save each episode's trajectory under this folder; rows hold the path.
        retry_errors: run again the episodes whose rows hold an error.
        on_start: called with the plan and the number of rows already done, before running.
        on_row: called with each row written.
        plan: a plan made earlier by :func:`make_plan` (skips the detector checks).
        on_warning: called for each malformed line of ``out`` that is skipped (default:
            :func:`warnings.warn`).

    Returns:
        A summary of the run.

    Raises:
        BenchConfigError: ``workers`` < 1.
        OutputPathError: ``out`` or ``trajectory_dir`` cannot be written (checked first).
        ResultsLockedError: another process is writing ``out``.
    """
    out = check_paths(out, trajectory_dir)
    if workers is not None and workers < 1:
        raise BenchConfigError(f"workers must be >= 1, got {workers}")
    workers = workers or default_workers()
    with ResultsLock(out):
        plan = plan or make_plan(config, data, trajectory_dir)
        with ResultsWriter(out) as writer:
            before = {r["key"]: r for r in read_results(out, on_warning).episodes}
            todo, earlier = _split_done(plan, before, retry_errors)
            skipped = plan.rows - sum(len(t.columns) for t in todo)
            writer.append({**plan.header(), "started": time.time(), "workers": workers, "ray": ray_address})
            t0 = time.perf_counter()
            results = _backend(todo, workers, ray_address)
            if on_start is not None:
                on_start(plan, skipped)
            written, errors, failed = _write_rows(results, writer, on_row)
    seconds = time.perf_counter() - t0
    failures = tuple([*failed, *earlier][:FAILURES_KEPT])
    return BenchRun(plan, out, plan.rows, skipped, written, errors, seconds, len(todo), len(earlier), failures)


def check_paths(out: str | Path, trajectory_dir: str | Path | None) -> Path:
    """``out`` as a path, after checking it and the trajectory folder can be written."""
    path = check_output_path(out, RESULTS_SUFFIXES, "results file")
    if trajectory_dir is not None:
        check_output_path(Path(trajectory_dir) / "trajectory.json", None, "trajectory folder")
    return path


def _split_done(plan: Plan, before: dict[str, Row], retry_errors: bool) -> tuple[list[Task], list[Row]]:
    """The tasks still to run, and the plan's rows in the file that hold an error and are kept."""
    failed = {k for k, r in before.items() if r.get("error")}
    done = set(before) - failed if retry_errors else set(before)
    keys = [c.key for t in plan.tasks for c in t.columns]
    earlier = [before[k] for k in keys if k in failed and k in done]
    return pending_tasks(plan, done), earlier


def _write_rows(
    results: Iterator[list[Row]], writer: ResultsWriter, on_row: RowCallback | None,
) -> tuple[int, int, list[Row]]:
    """Append every row of ``results``; returns the rows written, those with an error, and the first of these."""
    written = errors = 0
    failed: list[Row] = []
    for rows in results:
        for row in rows:
            writer.append(row)
            written += 1
            if row.get("error"):
                errors += 1
                if len(failed) < FAILURES_KEPT:
                    failed.append(row)
            if on_row is not None:
                on_row(row)
    return written, errors, failed


def _backend(tasks: list[Task], workers: int, ray_address: str | None) -> Iterator[list[Row]]:
    """The rows of ``tasks`` from the chosen backend; a pool's processes are started here."""
    if ray_address:
        from llmdr.bench.ray_backend import run_ray

        return run_ray(tasks, ray_address, workers)
    if workers <= 1 or len(tasks) <= 1:
        return run_inline(tasks)
    gen = run_pool(tasks, workers)
    return _primed(gen)


def _primed(gen: Iterator[list[Row]]) -> Iterator[list[Row]]:
    """Start ``gen`` now (forking the pool) and hand back an iterator over all of it."""
    try:
        first = next(gen)
    except StopIteration:
        return iter(())

    def chain() -> Iterator[list[Row]]:
        yield first
        yield from gen

    return chain()
