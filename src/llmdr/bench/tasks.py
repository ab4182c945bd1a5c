"""Benchmark tasks: what one worker runs (one episode) and the results rows it returns.

A :class:`Task` is small and picklable: the instance set's path and index, the
:class:`~llmdr.results.RunConfig`, and the columns (:class:`Column`) that share that
exact run, e.g. two LLM columns that both fell back to the rule engine. The worker
builds the policy and detector from their specs itself (an LLM detector holds an HTTP
client), keeps them and the loaded instance sets for the next task, and turns any
exception into an error row instead of raising.

Generated sets (``generate:map=...,agents=...``, see :mod:`llmdr.bench.config`) are drawn
here too: :func:`generated_set` makes the instances from the spec alone, and
:func:`write_generated_set` stores the first ones in the cache folder
(``$LLMDR_CACHE/sets``, else ``~/.cache/llmdr/sets``) as an ordinary set file, which the
run reads like any other. A worker that cannot see that file (another machine) draws the
same instances again from :attr:`SetRef.generate`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import socket
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from llmdr.api import run_episode
from llmdr.bench.config import RANDOM_MAP_RE, GeneratedSet, parse_generated
from llmdr.detection import DeadlockDetector
from llmdr.generators import random_instance, random_map, warehouse_map
from llmdr.grid import Grid, read_map
from llmdr.instance import Instance, InstanceSet, data_dir, default_max_steps, load_instance_set, validate_instance
from llmdr.llm.cache import default_cache_dir
from llmdr.policies import Policy
from llmdr.provenance import code_fingerprint
from llmdr.registry import make_detector, make_policy, method_needs, policy_fingerprint
from llmdr.results import EpisodeResult, RunConfig

# Detector info summed per episode (EpisodeResult.extra["detector"]), copied to columns of the row.
LLM_FIELDS = ("llm_calls", "prompt_tokens", "completion_tokens", "cost_usd", "cache_hits", "retries", "repairs", "fallbacks", "breaker_open")
TRACEBACK_LINES = 12
_SET_CACHE = 4

_sets: dict[tuple[str, str | None], InstanceSet] = {}
_policies: dict[str, Policy] = {}
_detectors: dict[str, DeadlockDetector] = {}


@dataclass(frozen=True)
class SetRef:
    """An instance set in a run.

    Attributes:
        id: its name in results, e.g. ``paper100/warehouse_64agents``.
        path: the JSON file.
        map: the map label of reports (``warehouse``, ``random32``, ...).
        agents: agents per instance.
        size: instances to run (after ``limit``).
        max_steps: the set's step limit.
        generate: a generated set's spec (``generate:map=...``), ``""`` for a set file; a
            worker without the file at ``path`` draws the instances from it.
    """

    id: str
    path: str
    map: str
    agents: int
    size: int
    max_steps: int
    generate: str = ""


@dataclass(frozen=True)
class Column:
    """One results row a task writes: the column's label and the episode's key.

    Attributes:
        label: the column (variant) label.
        method_label: the method entry's label (without ``DWL=.. EPL=..``).
        section: the method entry's index.
        key: the episode's unique key in the results file.
        requested_detector: the detector the method asked for.
        detector_note: why another detector ran instead (``""`` if none).
    """

    label: str
    method_label: str
    section: int
    key: str
    requested_detector: str
    detector_note: str = ""


@dataclass(frozen=True)
class Task:
    """One episode to run, and the rows to write for it."""

    set: SetRef
    data: str | None
    index: int
    config: RunConfig
    columns: tuple[Column, ...]
    bench: str
    trajectory_dir: str | None = None


def episode_key(set_id: str, index: int, label: str, config: RunConfig) -> str:
    """The unique key of one results row: set, instance, column, run-config hash, for a method that uses a
    policy with a weights file, that file's digest (``|w=...``; see :func:`llmdr.registry.policy_fingerprint`),
    and the code's digest (``|c=...``; :func:`llmdr.provenance.code_fingerprint`): new weights and new code are
    new episodes (:func:`llmdr.bench.store.episode_identity` is the key without them)."""
    weights = policy_fingerprint(config.policy) if method_needs(config.method).policy else None
    return (f"{set_id}|{index}|{label}|{config.digest()}" + (f"|w={weights}" if weights else "")
            + f"|c={code_fingerprint()}")


def _instance_set(ref: SetRef, data: str | None) -> InstanceSet:
    """This worker's instances of ``ref``: its file, else (a generated set) drawn again."""
    key = (ref.path, data)
    if key not in _sets:
        while len(_sets) >= _SET_CACHE:
            _sets.pop(next(iter(_sets)))
        if ref.generate and not Path(ref.path).is_file():
            _sets[key] = generated_set(parse_generated(ref.generate), ref.size, data)
        else:
            _sets[key] = load_instance_set(ref.path, data=data, validate=False)
    return _sets[key]


# -- generated sets -------------------------------------------------------------------------
def generated_map(gs: GeneratedSet, index: int, data: str | Path | None) -> Grid:
    """The map of instance ``index``: a random map seeded ``seed + index``, a generated
    warehouse, or ``<data>/maps/NAME.map``."""
    m = RANDOM_MAP_RE.match(gs.map)
    if m is not None:
        return random_map(int(m.group("h")), int(m.group("w")), float(m.group("d")), seed=gs.seed + index)
    if gs.map.startswith("warehouse-"):
        try:
            return warehouse_map(gs.map)
        except ValueError:
            pass  # not a generator name: a map file of that name
    return read_map(data_dir(data) / "maps" / f"{gs.map}.map")


def generated_set(gs: GeneratedSet, count: int, data: str | Path | None = None) -> InstanceSet:
    """The first ``count`` instances of a generated set (instance ``i`` drawn with seed ``seed + i``).

    Args:
        gs: the set.
        count: how many (at most ``gs.instances``).
        data: the data directory, for a map read from ``<data>/maps``.

    Returns:
        The validated instances, named ``MAP_Nagents#i``.
    """
    fixed = None if RANDOM_MAP_RE.match(gs.map) else generated_map(gs, 0, data)
    out: list[Instance] = []
    for i in range(min(count, gs.instances)):
        grid = fixed or generated_map(gs, i, data)
        limit = gs.max_steps or default_max_steps(grid, 0)
        out.append(random_instance(grid, gs.agents, seed=gs.seed + i, max_steps=limit, name=f"{gs.name}#{i}"))
    return InstanceSet(gs.name, gs.agents, max(inst.max_steps for inst in out), tuple(out), gs.map)


def generated_path(gs: GeneratedSet, count: int, folder: Path | None = None) -> Path:
    """Where :func:`write_generated_set` keeps the first ``count`` instances of ``gs``."""
    digest = hashlib.sha256(gs.spec.encode()).hexdigest()[:12]
    return (folder or default_cache_dir() / "sets") / f"{gs.name}-{digest}-{count}.json"


def write_generated_set(gs: GeneratedSet, count: int, data: str | Path | None = None, folder: Path | None = None) -> Path:
    """The set file of the first ``count`` instances of ``gs``, written unless already there.

    The file is an ordinary instance set (a ``grid`` per instance, so it needs no data
    directory) with the spec under ``"generated"``; it is written to a temporary name and
    renamed, so concurrent runs never read half a file.

    Returns:
        The file's path (:func:`generated_path`).
    """
    path = generated_path(gs, min(count, gs.instances), folder)
    if path.is_file():
        return path
    inst_set = generated_set(gs, count, data)
    doc = {"name": gs.name, "num_agents": gs.agents, "max_steps": inst_set.max_steps, "generated": gs.spec,
           "instances": [{"grid": inst.grid.to_rows(), "starts": inst.starts.tolist(), "goals": inst.goals.tolist()}
                         for inst in inst_set.instances]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc))
    os.replace(tmp, path)
    return path


def _policy(spec: str) -> Policy:
    """This worker's policy for ``spec`` (built once; ``reset`` prepares each episode)."""
    if spec not in _policies:
        _policies[spec] = make_policy(spec)
    return _policies[spec]


def _detector(spec: str) -> DeadlockDetector:
    """This worker's detector for ``spec``, built once (an LLM detector keeps its client and cache)."""
    if spec not in _detectors:
        _detectors[spec] = make_detector(spec)
    return _detectors[spec]


def run_task(task: Task) -> list[dict[str, Any]]:
    """Run the task's episode; one row per column. Never raises for a failing episode.

    Besides the metrics, a row holds ``cpu_time`` and ``peak_rss_mb``: the worker's peak
    resident memory during the episode (Linux; ``None`` elsewhere), the process's own
    footprint (imports, the model) included.
    """
    measured = reset_peak_rss()
    t0, cpu0 = time.perf_counter(), time.process_time()
    cfg = task.config
    try:
        inst = _instance_set(task.set, task.data).instances[task.index]
        validate_instance(inst)
        needs = method_needs(cfg.method)
        policy = _policy(cfg.policy) if needs.policy else None
        detector = _detector(cfg.detector) if needs.detector else None
        episode = run_episode(inst, cfg, policy=policy, detector=detector)
        traj = _save_trajectory(task, episode.trajectory) if task.trajectory_dir else None
        base = result_fields(episode.result, traj)
    except Exception as exc:  # recorded in the row; the run goes on
        base = error_fields(exc, time.perf_counter() - t0, task.set.max_steps)
    base["cpu_time"] = round(time.process_time() - cpu0, 6)
    base["peak_rss_mb"] = peak_rss_mb() if measured else None
    return [episode_row(task, col, base) for col in task.columns]


def reset_peak_rss() -> bool:
    """Reset this process's peak resident set size (Linux ``/proc/self/clear_refs``); ``False`` where not possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def peak_rss_mb() -> float | None:
    """This process's peak resident set size since the last :func:`reset_peak_rss`, in MiB (``VmHWM``)."""
    try:
        status = Path("/proc/self/status").read_text()
    except OSError:
        return None
    m = re.search(r"^VmHWM:\s+(\d+)\s+kB", status, re.MULTILINE)
    return round(int(m.group(1)) / 1024, 1) if m else None


def result_fields(result: EpisodeResult, trajectory: str | None) -> dict[str, Any]:
    """The metric columns of a row from an episode's result."""
    stats = dict(result.extra.get("detector", {}))
    fields: dict[str, Any] = {
        "instance_name": result.instance,
        "success": result.success,
        "isr": result.isr,
        "steps": result.steps,
        "sum_of_costs": result.sum_of_costs,
        "makespan": result.makespan,
        "lower_bound": result.lower_bound,
        "detection_loops": result.detection_loops,
        "deadlocks": result.deadlocks,
        "deadlocked_agents": result.deadlocked_agents,
        "involvements": result.involvements,
        "wall_time": round(result.wall_time, 6),
        "loop_time": round(float(result.extra["loop_time"]), 6) if "loop_time" in result.extra else None,
        "policy_name": result.extra.get("policy", {}).get("name"),
        "policy_weights": result.extra.get("policy", {}).get("weights"),
    }
    fields.update({k: stats.get(k, 0) for k in LLM_FIELDS})
    fields["tokens"] = fields["prompt_tokens"] + fields["completion_tokens"]
    fields["detector_stats"] = stats
    fields["trajectory"] = trajectory
    fields["error"] = None
    if "lacam" in result.extra:  # a search method's outcome: solved, unsolvable or timeout
        fields["lacam"] = dict(result.extra["lacam"])
    return fields


def error_fields(exc: BaseException, wall: float, max_steps: int) -> dict[str, Any]:
    """The columns of a row for an episode that raised: the error and its traceback's tail."""
    tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
    return {
        "success": False,
        "steps": max_steps,
        "wall_time": round(wall, 6),
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(tb).splitlines()[-TRACEBACK_LINES:],
    }


def episode_row(task: Task, col: Column, fields: dict[str, Any]) -> dict[str, Any]:
    """A full ``episode`` row: identity, settings, then ``fields`` (metrics or the error)."""
    cfg = task.config
    needs = method_needs(cfg.method)
    return {
        "kind": "episode",
        "key": col.key,
        "bench": task.bench,
        "config_hash": cfg.digest(),
        "code": code_fingerprint(),
        "method": col.label,
        "method_label": col.method_label,
        "section": col.section,
        "method_kind": cfg.method_kind,
        "policy": cfg.policy if needs.policy else None,
        "detector": cfg.detector if needs.detector else None,
        "requested_detector": col.requested_detector if needs.detector else None,
        "detector_note": col.detector_note,
        "dwl": cfg.detection_window,
        "epl": cfg.plan_length,
        "seed": cfg.seed,
        "set": task.set.id,
        "map": task.set.map,
        "agents": task.set.agents,
        "instance": task.index,
        "max_steps": cfg.max_steps or task.set.max_steps,
        **fields,
        "config": cfg.to_dict(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "finished": time.time(),
    }


def _save_trajectory(task: Task, trajectory: Any) -> str:
    col = task.columns[0]
    slug = re.sub(r"[^A-Za-z0-9_.=-]+", "_", col.label).strip("_")
    path = Path(task.trajectory_dir or ".") / task.set.id.replace("/", "__") / slug / f"{task.index}-s{task.config.seed}.json"
    return str(trajectory.save(path))
