"""Run a benchmark: plan it, skip what the results file already holds, run the rest in
parallel, append every finished episode at once.

Backends: in this process (``workers=1``), a local process pool (``workers > 1``,
default: the usable cores) or Ray (``ray_address``; see :mod:`llmdr.bench.ray_backend`).
The pool forks where the platform allows it, so policies and detectors registered in
this process (plugins, tests) exist in the workers too; the workers are started before
anything else (a progress bar's thread) runs.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from llmdr.bench.config import BenchConfig
from llmdr.bench.plan import Plan, plan_tasks
from llmdr.bench.preflight import check_policies, resolve_detectors
from llmdr.bench.store import ResultsWriter, done_keys
from llmdr.bench.tasks import Task, run_task

Row = dict[str, Any]
RowCallback = Callable[[Row], None]
IN_FLIGHT_PER_WORKER = 4


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def make_plan(
    config: BenchConfig, data: str | Path | None = None, trajectory_dir: str | Path | None = None,
) -> Plan:
    """Check the policies and detectors (falling back where a method says so) and list the tasks."""
    check_policies(config)
    run_config, choices = resolve_detectors(config)
    return plan_tasks(config, run_config, choices, data, str(trajectory_dir) if trajectory_dir else None)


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


def run_pool(tasks: Sequence[Task], workers: int) -> Iterator[list[Row]]:
    """Each task's rows as it finishes, from a pool of ``workers`` processes.

    At most ``IN_FLIGHT_PER_WORKER * workers`` tasks are queued at a time, so an
    interrupted run has little to throw away.
    """
    todo = iter(tasks)
    limit = IN_FLIGHT_PER_WORKER * workers
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context())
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
    """

    plan: Plan
    out: Path
    total: int
    skipped: int
    written: int
    errors: int
    seconds: float
    episodes: int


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
) -> BenchRun:
    """Run (or resume) a benchmark, appending one row per finished episode to ``out``.

    Args:
        config: the benchmark.
        out: the JSONL results file; rows already there are not run again.
        workers: processes (default: the usable cores; 1 runs in this process).
        ray_address: run on Ray instead: ``local`` starts a local instance, ``auto`` or
            ``HOST:PORT`` joins a cluster (workers then need the data at the same path).
        data: the data directory (default ``$LLMDR_DATA``).
        trajectory_dir: save each episode's trajectory under this folder; rows hold the path.
        retry_errors: run again the episodes whose rows hold an error.
        on_start: called with the plan and the number of rows already done, before running.
        on_row: called with each row written.
        plan: a plan made earlier by :func:`make_plan` (skips the detector checks).

    Returns:
        A summary of the run.
    """
    plan = plan or make_plan(config, data, trajectory_dir)
    out = Path(out)
    writer = ResultsWriter(out)
    done = done_keys(out, retry_errors) if out.stat().st_size else set()
    todo = pending_tasks(plan, done)
    skipped = plan.rows - sum(len(t.columns) for t in todo)
    workers = workers or default_workers()
    written = errors = 0
    t0 = time.perf_counter()
    with writer:
        writer.append({**plan.header(), "started": time.time(), "workers": workers, "ray": ray_address})
        results = _backend(todo, workers, ray_address)
        if on_start is not None:
            on_start(plan, skipped)
        for rows in results:
            for row in rows:
                writer.append(row)
                written += 1
                errors += bool(row.get("error"))
                if on_row is not None:
                    on_row(row)
    return BenchRun(plan, out, plan.rows, skipped, written, errors, time.perf_counter() - t0, len(todo))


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
