"""MAPF instances: validation, MovingAI ``.scen`` files and the shared JSON instance sets.

Instance-set JSON (as in ``$LLMDR_DATA/*/*.json``)::

    {"name": str, "map": "<stem in maps/>" | absent, "num_agents": int, "max_steps": int,
     "instances": [{"starts": [[row, col], ...], "goals": [...], "grid": [rows] (optional)}]}

Every field is checked: a missing key, a wrong type, a coordinate that is not an integer
(``1.5``, ``"3"``, ``true``) or a pair that is not ``[row, col]`` is an :class:`InstanceError`
naming the file and the instance index; nothing is truncated or reshaped.

Step limits: an instance made without one (:func:`make_instance`, :func:`read_scen`,
:func:`llmdr.generators.random_instance` with ``max_steps=None``) gets
:func:`default_max_steps`: ``max(256, 2 * (height + width), 2 * lower bound)``, so a large
map does not fail by construction.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.distances import components, distance_table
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
            arr = cells_array(getattr(self, attr), f"{self.name}: {attr}")
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)

    @property
    def num_agents(self) -> int:
        return int(self.starts.shape[0])


def cells_array(value: Any, what: str) -> IntArray:
    """``(n, 2)`` int64 cells from ``[row, col]`` pairs; never truncates or reshapes.

    Args:
        value: a sequence of pairs or an array of shape ``(n, 2)`` (``[]`` is ``(0, 2)``).
        what: names the field in the error message.

    Returns:
        A new ``(n, 2)`` int64 array. Raises :class:`InstanceError` for ragged lists, pairs
        of another length, booleans, strings or non-integral numbers.
    """
    try:
        arr = np.asarray(value)
    except ValueError:
        raise InstanceError(f"{what}: expected a list of [row, col] pairs, got a ragged list") from None
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InstanceError(f"{what}: expected a list of [row, col] pairs, got shape {arr.shape}")
    if arr.dtype.kind not in "iuf":
        raise InstanceError(f"{what}: coordinates must be integers, values such as {arr.flat[0].item()!r}")
    if arr.dtype.kind == "f" and not (np.isfinite(arr).all() and (arr == np.round(arr)).all()):
        bad = arr[~(np.isfinite(arr) & (arr == np.round(arr)))][0]
        raise InstanceError(f"{what}: coordinates must be integers, got {bad.item()!r}")
    return arr.astype(np.int64)


def validate_instance(inst: Instance, source: str | None = None) -> None:
    """Raise :class:`InstanceError` naming the agent and cell if the instance is unusable.

    Checks: equal numbers of starts and goals, cells inside the map and free, no two
    agents sharing a start or a goal, every goal reachable from its start (same connected
    region: :func:`~llmdr.distances.components`, one labelling per map; no distance field).
    """
    where = source or inst.name
    if inst.num_agents == 0:
        raise InstanceError(f"{where}: the instance has no agents")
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
    labels = components(inst.grid)
    cut_off = labels[inst.starts[:, 0], inst.starts[:, 1]] != labels[inst.goals[:, 0], inst.goals[:, 1]]
    bad = np.flatnonzero(cut_off)
    if bad.size:
        i = int(bad[0])
        raise InstanceError(
            f"{where}: agent {i}: goal {inst.goals[i].tolist()} is unreachable from start {inst.starts[i].tolist()}"
        )


def make_instance(grid: Grid, starts: Any, goals: Any, max_steps: int | None = None, name: str = "instance") -> Instance:
    """Build and validate an instance from ``[row, col]`` lists.

    Args:
        grid: the map.
        starts: ``[row, col]`` per agent.
        goals: ``[row, col]`` per agent.
        max_steps: the step limit; ``None``: :func:`default_max_steps`.
        name: the instance's label.

    Returns:
        The validated instance (:class:`InstanceError` when it is not usable).
    """
    inst = Instance(grid, cells_array(starts, f"{name}: starts"), cells_array(goals, f"{name}: goals"),
                    max_steps=DEFAULT_MAX_STEPS if max_steps is None else max_steps, name=name)
    validate_instance(inst)
    return inst if max_steps is not None else with_default_max_steps(inst)


def default_max_steps(grid: Grid, bound: int) -> int:
    """The step limit of an instance given without one: ``max(256, 2 * (height + width), 2 * bound)``.

    Args:
        grid: the map (the limit grows with its size).
        bound: the instance's makespan lower bound (the limit leaves room for twice that).
    """
    return max(DEFAULT_MAX_STEPS, 2 * (grid.height + grid.width), 2 * bound)


def with_default_max_steps(inst: Instance) -> Instance:
    """``inst`` with :func:`default_max_steps` as its step limit (call after validating it)."""
    return replace(inst, max_steps=default_max_steps(inst.grid, lower_bound(inst)))


def lower_bound(inst: Instance) -> int:
    """Makespan lower bound: the longest single-agent shortest path.

    Reads the instance's shared :func:`~llmdr.distances.distance_table` (computed once and
    then reused by the episode's environment), so a lower bound taken before an episode
    costs nothing extra. An unreachable goal gives :data:`~llmdr.distances.UNREACHABLE`.
    """
    if inst.num_agents == 0:
        return 0
    return int(distance_table(inst.grid, inst.goals).of(inst.starts).max())


def read_scen(path: str | Path, grid: Grid, num_agents: int | None = None, max_steps: int | None = None) -> Instance:
    """Read a MovingAI ``.scen`` file (x is our col, y our row), taking the first ``num_agents`` rows.

    Args:
        path: the ``.scen`` file.
        grid: its map.
        num_agents: rows to take (>= 1); ``None`` takes them all.
        max_steps: the step limit; ``None``: :func:`default_max_steps`.

    Returns:
        The validated instance; :class:`InstanceError` names the file and line at fault.
    """
    p = Path(path)
    if num_agents is not None and num_agents < 1:
        raise InstanceError(f"{p}: the number of agents must be >= 1, got {num_agents}")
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
    if not starts:
        raise InstanceError(f"{p}: the scenario has no agents")
    if num_agents is not None and len(starts) < num_agents:
        raise InstanceError(f"{p}: asked for {num_agents} agents, the file has {len(starts)}")
    inst = Instance(grid, np.array(starts), np.array(goals), max_steps=DEFAULT_MAX_STEPS if max_steps is None else max_steps,
                    name=f"{p.stem}:{len(starts)}")
    validate_instance(inst, source=str(p))
    return inst if max_steps is not None else with_default_max_steps(inst)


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

    Returns:
        The set. A malformed file is an :class:`InstanceError` naming the file (and the
        instance index for a bad instance).
    """
    path = resolve_set_path(spec, data)
    doc = _read_set_document(path)
    name = str(doc.get("name", path.stem))
    num_agents, max_steps = (_positive_int(doc, key, str(path)) for key in ("num_agents", "max_steps"))
    raws = doc["instances"]
    if not isinstance(raws, list) or not raws:
        raise InstanceError(f"{path}: 'instances' must be a non-empty list, got {_describe(raws)}")
    shared = _shared_map(doc, path, data)
    out = []
    for i, raw in enumerate(raws):
        where = f"{path} instance {i}"
        inst = _parse_instance(raw, shared, where, max_steps, f"{name}#{i}")
        if inst.num_agents != num_agents:
            raise InstanceError(f"{where}: has {inst.num_agents} agents, the set says {num_agents}")
        if validate:
            validate_instance(inst, source=where)
        out.append(inst)
    return InstanceSet(name, num_agents, max_steps, tuple(out), doc.get("map"))


def _read_set_document(path: Path) -> dict[str, Any]:
    """The set file's JSON object, with its required keys present."""
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InstanceError(f"{path}, line {exc.lineno}: invalid JSON ({exc.msg})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InstanceError(f"{path}: cannot read instance set ({exc})") from None
    if not isinstance(doc, dict):
        raise InstanceError(f"{path}: expected a JSON object, got {_describe(doc)}")
    for key in ("num_agents", "max_steps", "instances"):
        if key not in doc:
            raise InstanceError(f"{path}: missing key {key!r}")
    return doc


def _describe(value: Any) -> str:
    """``list of 0 items``, ``str '3'``: a short description of a JSON value for a message."""
    if isinstance(value, (list, dict)):
        return f"{type(value).__name__} of {len(value)} items"
    return f"{type(value).__name__} {value!r}"


def _positive_int(doc: dict[str, Any], key: str, where: str) -> int:
    value = doc[key]
    if type(value) is not int or value < 1:
        raise InstanceError(f"{where}: {key!r} must be a positive integer, got {_describe(value)}")
    return value


def _shared_map(doc: dict[str, Any], path: Path, data: str | Path | None) -> Grid | None:
    """The map named by the set's ``"map"`` key, read from ``<data>/maps``; ``None`` without one."""
    if "map" not in doc:
        return None
    if not isinstance(doc["map"], str) or not doc["map"]:
        raise InstanceError(f"{path}: 'map' must be a map name, got {_describe(doc['map'])}")
    root = Path(data) if data is not None else path.parent.parent
    return read_map(root / "maps" / f"{doc['map']}.map")


def _parse_instance(raw: Any, shared: Grid | None, where: str, max_steps: int, name: str) -> Instance:
    """One entry of ``instances``: its grid (own or the set's) and its checked cells."""
    if not isinstance(raw, dict):
        raise InstanceError(f"{where}: expected an object with 'starts' and 'goals', got {_describe(raw)}")
    for key in ("starts", "goals"):
        if key not in raw:
            raise InstanceError(f"{where}: missing key {key!r}")
    grid = shared
    if "grid" in raw:
        rows = raw["grid"]
        if not isinstance(rows, list) or not rows or not all(isinstance(r, str) for r in rows):
            raise InstanceError(f"{where}: 'grid' must be a non-empty list of row strings, got {_describe(rows)}")
        try:
            grid = Grid.from_rows(rows, name=name, source=where)
        except MapFormatError as exc:
            raise InstanceError(str(exc)) from None
    if grid is None:
        raise InstanceError(f"{where}: has no 'grid' and the set names no 'map'")
    starts, goals = (_json_cells(raw[key], f"{where}: {key!r}") for key in ("starts", "goals"))
    return Instance(grid, starts, goals, max_steps, name)


def _json_cells(value: Any, what: str) -> IntArray:
    """``(n, 2)`` cells from a JSON list of ``[row, col]`` integer pairs (no bools, floats or strings)."""
    if not isinstance(value, list) or not value:
        raise InstanceError(f"{what}: expected a non-empty list of [row, col] pairs, got {_describe(value)}")
    for j, pair in enumerate(value):
        if not isinstance(pair, list) or len(pair) != 2:
            raise InstanceError(f"{what}: agent {j}: expected a [row, col] pair, got {pair!r}")
        if not all(type(v) is int for v in pair):
            raise InstanceError(f"{what}: agent {j}: coordinates must be integers, got {pair!r}")
    return np.array(value, dtype=np.int64)
