"""MAPF instances: validation, MovingAI ``.scen`` files and the shared JSON instance sets.

Instance-set JSON (as in ``$LLMDR_DATA/*/*.json``)::

    {"name": str, "map": "<stem in maps/>" | absent, "num_agents": int, "max_steps": int,
     "instances": [{"starts": [[row, col], ...], "goals": [...], "grid": [rows] (optional)}]}
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.distances import UNREACHABLE, distance_fields
from llmdr.errors import InstanceError, MapFormatError
from llmdr.grid import Grid, read_map
from llmdr.types import Coord, IntArray

DATA_ENV = "LLMDR_DATA"
DEFAULT_MAX_STEPS = 256


@dataclass(frozen=True, eq=False)
class Instance:
    """One MAPF problem.

    Attributes:
        grid: the map.
        starts: ``(num_agents, 2)`` start cells ``(row, col)``.
        goals: ``(num_agents, 2)`` goal cells.
        max_steps: the step limit; a failed episode's length.
        name: a label such as ``warehouse_64agents#3``.
    """

    grid: Grid
    starts: IntArray
    goals: IntArray
    max_steps: int = DEFAULT_MAX_STEPS
    name: str = "instance"

    def __post_init__(self) -> None:
        for attr in ("starts", "goals"):
            arr = np.array(getattr(self, attr), dtype=np.int64).reshape(-1, 2)
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)

    @property
    def num_agents(self) -> int:
        return int(self.starts.shape[0])


def validate_instance(inst: Instance, source: str | None = None) -> None:
    """Raise :class:`InstanceError` naming the agent and cell if the instance is unusable.

    Checks: equal numbers of starts and goals, cells inside the map and free, no two
    agents sharing a start or a goal, every goal reachable from its start.
    """
    where = source or inst.name
    if inst.starts.shape != inst.goals.shape:
        raise InstanceError(f"{where}: {len(inst.starts)} starts but {len(inst.goals)} goals")
    if inst.max_steps <= 0:
        raise InstanceError(f"{where}: max_steps must be positive, got {inst.max_steps}")
    for kind, cells in (("start", inst.starts), ("goal", inst.goals)):
        seen: dict[Coord, int] = {}
        for i, (r, c) in enumerate(cells.tolist()):
            if not inst.grid.in_bounds((r, c)):
                raise InstanceError(f"{where}: agent {i}: {kind} [{r}, {c}] is outside the {inst.grid.height}x{inst.grid.width} map")
            if inst.grid.obstacles[r, c]:
                raise InstanceError(f"{where}: agent {i}: {kind} [{r}, {c}] is on an obstacle")
            if (r, c) in seen:
                raise InstanceError(f"{where}: agents {seen[(r, c)]} and {i} share the {kind} [{r}, {c}]")
            seen[(r, c)] = i
    fields = distance_fields(inst.grid, [tuple(g) for g in inst.goals.tolist()])
    d = fields[np.arange(inst.num_agents), inst.starts[:, 0], inst.starts[:, 1]]
    bad = np.nonzero(d >= UNREACHABLE)[0]
    if bad.size:
        i = int(bad[0])
        raise InstanceError(
            f"{where}: agent {i}: goal {inst.goals[i].tolist()} is unreachable from start {inst.starts[i].tolist()}"
        )


def make_instance(grid: Grid, starts: Any, goals: Any, max_steps: int = DEFAULT_MAX_STEPS, name: str = "instance") -> Instance:
    """Build and validate an instance from ``[row, col]`` lists."""
    try:
        inst = Instance(grid, np.asarray(starts), np.asarray(goals), max_steps=max_steps, name=name)
    except ValueError as exc:
        raise InstanceError(f"{name}: starts and goals must be lists of [row, col] pairs ({exc})") from None
    validate_instance(inst)
    return inst


def lower_bound(inst: Instance) -> int:
    """Makespan lower bound: the longest single-agent shortest path."""
    fields = distance_fields(inst.grid, [tuple(g) for g in inst.goals.tolist()])
    d = fields[np.arange(inst.num_agents), inst.starts[:, 0], inst.starts[:, 1]]
    return int(d.max()) if d.size else 0


def read_scen(path: str | Path, grid: Grid, num_agents: int | None = None, max_steps: int = DEFAULT_MAX_STEPS) -> Instance:
    """Read a MovingAI ``.scen`` file (x is our col, y our row), taking the first ``num_agents`` rows."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise InstanceError(f"{p}: cannot read scenario file ({exc.strerror})") from None
    starts: list[Coord] = []
    goals: list[Coord] = []
    for ln, line in enumerate(lines, start=1):
        parts = line.split()
        if not parts or parts[0].lower() == "version":
            continue
        if len(parts) < 8:
            raise InstanceError(f"{p}, line {ln}: expected 9 tab-separated fields, got {len(parts)}")
        try:
            w, h = int(parts[2]), int(parts[3])
            sx, sy, gx, gy = (int(v) for v in parts[4:8])
        except ValueError:
            raise InstanceError(f"{p}, line {ln}: non-integer size or coordinate in {line!r}") from None
        if (h, w) != grid.shape:
            raise InstanceError(f"{p}, line {ln}: scenario is for a {h}x{w} map, the map is {grid.height}x{grid.width}")
        starts.append((sy, sx))
        goals.append((gy, gx))
        if num_agents is not None and len(starts) == num_agents:
            break
    if num_agents is not None and len(starts) < num_agents:
        raise InstanceError(f"{p}: asked for {num_agents} agents, the file has {len(starts)}")
    inst = Instance(grid, np.array(starts), np.array(goals), max_steps=max_steps, name=f"{p.stem}:{len(starts)}")
    validate_instance(inst, source=str(p))
    return inst


def data_dir(path: str | Path | None = None) -> Path:
    """The benchmark data directory: ``path``, else ``$LLMDR_DATA``; raises if neither exists."""
    chosen = path if path is not None else os.environ.get(DATA_ENV)
    if chosen is None:
        raise FileNotFoundError(f"no data directory: pass one or set {DATA_ENV} (e.g. {DATA_ENV}=../shared/benchmarks)")
    p = Path(chosen)
    if not p.is_dir():
        raise FileNotFoundError(f"data directory {p} does not exist")
    return p


@dataclass(frozen=True)
class InstanceSet:
    """A named list of instances read from one JSON file."""

    name: str
    num_agents: int
    max_steps: int
    instances: tuple[Instance, ...]
    map_name: str | None = None

    def __len__(self) -> int:
        return len(self.instances)


def resolve_set_path(spec: str | Path, data: str | Path | None = None) -> Path:
    """A set file path: an existing path, or ``SUBDIR/NAME`` (``.json`` optional) in the data directory."""
    p = Path(spec)
    if p.is_file():
        return p
    name = p if p.suffix == ".json" else p.with_suffix(".json")
    candidate = data_dir(data) / name
    if candidate.is_file():
        return candidate
    raise FileNotFoundError(f"instance set {spec!r} not found (looked at {p} and {candidate})")


def load_instance_set(spec: str | Path, data: str | Path | None = None, validate: bool = True) -> InstanceSet:
    """Load an instance-set JSON; maps named by ``"map"`` are read from ``<data>/maps``.

    Args:
        spec: a file path or ``paper100/warehouse_64agents`` relative to the data directory.
        data: the data directory (default ``$LLMDR_DATA``, or the set file's grandparent).
        validate: check every instance with :func:`validate_instance`.
    """
    path = resolve_set_path(spec, data)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InstanceError(f"{path}, line {exc.lineno}: invalid JSON ({exc.msg})") from None
    for key in ("num_agents", "max_steps", "instances"):
        if key not in doc:
            raise InstanceError(f"{path}: missing key {key!r}")
    name = str(doc.get("name", path.stem))
    shared: Grid | None = None
    if "map" in doc:
        root = Path(data) if data is not None else path.parent.parent
        shared = read_map(root / "maps" / f"{doc['map']}.map")
    out = []
    for i, raw in enumerate(doc["instances"]):
        grid = shared
        if "grid" in raw:
            try:
                grid = Grid.from_rows(list(raw["grid"]), name=f"{name}#{i}", source=f"{path} instance {i}")
            except MapFormatError as exc:
                raise InstanceError(str(exc)) from None
        if grid is None:
            raise InstanceError(f"{path}: instance {i} has no 'grid' and the set names no 'map'")
        inst = Instance(grid, np.asarray(raw["starts"]), np.asarray(raw["goals"]), int(doc["max_steps"]), f"{name}#{i}")
        if inst.num_agents != int(doc["num_agents"]):
            raise InstanceError(f"{path}: instance {i} has {inst.num_agents} agents, the set says {doc['num_agents']}")
        if validate:
            validate_instance(inst, source=f"{path} instance {i}")
        out.append(inst)
    return InstanceSet(name, int(doc["num_agents"]), int(doc["max_steps"]), tuple(out), doc.get("map"))
