"""The solution validator: legal moves, no vertex or swap conflicts, a correct reported result.

Every solver and runner test uses :func:`validate_paths`; ``llmdr validate`` runs
:func:`validate_trajectory_file` on a trajectory JSON, which checks the whole document:

1. structure: the format string, every field present and non-null, the types (``success``
   a bool, counts integers, coordinates ``[row, col]`` pairs of integers), one path per agent
   of ``steps + 1`` positions, as many goals as starts, a rectangular grid of ``.`` and ``@``;
2. starts and goals on free cells, each agent's own;
3. the paths: legal moves, no vertex or swap conflict (:func:`validate_paths`), under the rules
   named by ``config.semantics`` (``dhc`` when absent; ``pogema``: :func:`check_pogema_paths`);
4. the ``config``: every :class:`~llmdr.results.RunConfig` setting present with its type and
   accepted by ``RunConfig``;
5. the outcome: ``success`` and ``steps`` against the paths, ``steps <= max_steps``, a failed
   run's ``steps == max_steps``, ``config.max_steps`` (when set) equal to ``max_steps``;
6. the ``events``: every field present, read by :meth:`llmdr.events.Event.from_json`, a start
   step in ``0..steps``, groups of distinct, existing agents;
7. the ``result`` block against the paths and events (success, steps, sum of costs, makespan,
   lower bound, ISR, deadlock groups, distinct agents, involvements; at least one detection
   loop per event).

Every failure raises one :class:`~llmdr.errors.SolutionError` whose message starts with the
field (``result.sum_of_costs: 4422 in the file, 4420 from the paths``) and names the agent
and step where there is one.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any, cast

import numpy as np

from llmdr.errors import (
    IllegalMoveError,
    SolutionError,
    SwapConflictError,
    TrajectoryFormatError,
    VertexConflictError,
    WrongResultError,
)
from llmdr.events import Event, EventFormatError
from llmdr.grid import Grid
from llmdr.instance import Instance, lower_bound
from llmdr.results import SEMANTICS, TRAJECTORY_FORMAT, EpisodeResult, RunConfig
from llmdr.types import IntArray

REQUIRED = ("instance", "grid", "starts", "goals", "paths", "success", "steps", "max_steps", "config", "result", "events")
EVENT_FIELDS = ("step", "loop", "candidates", "groups", "roles", "decided_by", "resolved_steps", "info")
NULLABLE_RESULT = frozenset({"makespan"})  # null exactly when the run failed
ISR_TOLERANCE = 1e-9
MAP_CHARS = frozenset(".@")
OPTIONAL_CONFIG = frozenset({"semantics"})  # settings added later: absent in older files, read as the default


# -- paths ----------------------------------------------------------------------------------
def _check_moves(grid: Grid, paths: IntArray) -> None:
    r, c = paths[..., 0], paths[..., 1]
    inside = (r >= 0) & (r < grid.height) & (c >= 0) & (c < grid.width)
    if not inside.all():
        a, t = (int(v) for v in np.argwhere(~inside)[0])
        raise IllegalMoveError(f"agent {a} is off the map at step {t}: {paths[a, t].tolist()}", (a,), t, tuple(paths[a, t].tolist()))
    blocked = grid.obstacles[r, c]
    if blocked.any():
        a, t = (int(v) for v in np.argwhere(blocked)[0])
        raise IllegalMoveError(f"agent {a} is on an obstacle at step {t}: {paths[a, t].tolist()}", (a,), t, tuple(paths[a, t].tolist()))
    jump = np.abs(np.diff(paths, axis=1)).sum(axis=2) > 1
    if jump.any():
        a, t = (int(v) for v in np.argwhere(jump)[0])
        raise IllegalMoveError(
            f"agent {a} jumps from {paths[a, t].tolist()} to {paths[a, t + 1].tolist()} at step {t + 1}",
            (a,), t + 1, tuple(paths[a, t + 1].tolist()),
        )


def _check_conflicts(grid: Grid, paths: IntArray) -> None:
    n, t1, _ = paths.shape
    flat = paths[..., 0] * grid.width + paths[..., 1]  # (N, T+1)
    for t in range(t1):
        cells = flat[:, t]
        uniq, counts = np.unique(cells, return_counts=True)
        if (counts > 1).any():
            cell = int(uniq[counts > 1][0])
            agents = tuple(int(a) for a in np.nonzero(cells == cell)[0])
            rc = divmod(cell, grid.width)
            raise VertexConflictError(f"agents {list(agents)} share cell {list(rc)} at step {t}", agents, t, rc)
        if t == 0:
            continue
        prev = flat[:, t - 1]
        moved = np.nonzero(prev != cells)[0]
        where = {int(prev[a]): int(a) for a in moved}
        for a in moved.tolist():
            b = where.get(int(cells[a]))
            if b is not None and b != a and cells[b] == prev[a]:
                rc = divmod(int(prev[a]), grid.width)
                raise SwapConflictError(f"agents {a} and {b} swap cells at step {t}", (a, b), t, rc)


def _check_outcome(paths: IntArray, goals: IntArray, success: bool | None, steps: int | None) -> None:
    """The reported ``steps`` (= ``T``) and ``success`` (all agents on their goals first at ``T``)."""
    t_last = paths.shape[1] - 1
    if steps is not None and steps != t_last:
        raise WrongResultError(f"steps: reported {steps} steps but the paths cover {t_last}", step=t_last)
    if success is None:
        return
    all_in = (paths == goals[:, None, :]).all(axis=2).all(axis=0)  # (T+1,)
    first = int(np.argmax(all_in)) if all_in.any() else None
    if success and first is not None and first != t_last:
        raise WrongResultError(f"success: reported success at step {t_last}, but all agents are on their goals "
                               f"first at step {first}", step=first)
    if success and first is None:
        off = tuple(int(a) for a in np.nonzero((paths[:, -1] != goals).any(axis=1))[0])
        shown = f"{list(off[:10])}{' ...' if len(off) > 10 else ''}"
        raise WrongResultError(f"success: reported success at step {t_last}, but agents {shown} are off their goals then",
                               off, t_last)
    if not success and first is not None:
        raise WrongResultError(f"success: reported failure, but all agents are on their goals at step {first}", step=first)


def validate_paths(
    grid: Grid,
    starts: Any,
    goals: Any,
    paths: Any,
    success: bool | None = None,
    steps: int | None = None,
    semantics: str = "dhc",
) -> None:
    """Raise a :class:`~llmdr.errors.SolutionError` subclass if the solution breaks a rule.

    Args:
        grid: the map.
        starts, goals: ``(num_agents, 2)`` cells.
        paths: ``(num_agents, T + 1, 2)`` cell of each agent at steps ``0..T``.
        success: the reported outcome; checked if given (success means every agent is
            on its goal at step ``T`` and at no earlier step).
        steps: the reported episode length; checked against ``T`` if given.
        semantics: the rules the paths were made under: ``dhc`` (every agent on the map to the
            end) or ``pogema`` (see :func:`check_pogema_paths`).
    """
    p = np.asarray(paths, dtype=np.int64)
    s = np.asarray(starts, dtype=np.int64).reshape(-1, 2)
    g = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
    if p.ndim != 3 or p.shape[0] != len(s) or p.shape[2] != 2 or p.shape[1] == 0:
        raise WrongResultError(f"paths must have shape (num_agents={len(s)}, T+1, 2), got {p.shape}")
    bad = np.nonzero((p[:, 0] != s).any(axis=1))[0]
    if bad.size:
        a = int(bad[0])
        raise IllegalMoveError(f"agent {a} starts at {p[a, 0].tolist()}, not at its start {s[a].tolist()}", (a,), 0)
    _check_moves(grid, p)
    if semantics == "pogema":
        check_pogema_paths(grid, p, g)
        _check_pogema_outcome(p, g, success, steps)
        return
    if semantics != "dhc":
        raise WrongResultError(f"semantics: {semantics!r} is not one of {SEMANTICS}")
    _check_conflicts(grid, p)
    _check_outcome(p, g, success, steps)


# -- POGEMA semantics -------------------------------------------------------------------------
def arrival_steps(paths: IntArray, goals: IntArray) -> IntArray:
    """``(num_agents,)`` the first step ``t >= 1`` at which each agent is on its goal (POGEMA: it
    leaves the map then); ``T + 1`` for an agent that never arrives."""
    at = (paths == goals[:, None, :]).all(axis=2)  # (N, T+1)
    at[:, 0] = False
    return np.where(at.any(axis=1), np.argmax(at, axis=1), paths.shape[1]).astype(np.int64)


def check_pogema_paths(grid: Grid, paths: IntArray, goals: IntArray) -> None:
    """The rules of :class:`llmdr.env.PogemaEnv` (``on_target="finish"``, ``collision_system="priority"``).

    An agent is on the map up to its arrival step (:func:`arrival_steps`) and stays recorded on its
    goal after it; agents on the map never share a cell; an agent enters a cell another agent
    leaves in the same step only when that agent has the lower index (POGEMA moves agents in
    index order, so swaps and rotations are impossible).

    Args:
        grid: the map; paths: ``(num_agents, T + 1, 2)``; goals: ``(num_agents, 2)``.
    """
    arrive = arrival_steps(paths, goals)
    flat = paths[..., 0] * grid.width + paths[..., 1]  # (N, T+1)
    t_idx = np.arange(paths.shape[1])
    moved_after = (t_idx[None, :] > arrive[:, None]) & (flat != (goals[:, 0] * grid.width + goals[:, 1])[:, None])
    if moved_after.any():
        a, t = (int(v) for v in np.argwhere(moved_after)[0])
        raise IllegalMoveError(f"agent {a} is off its goal at step {t} after leaving the map at step {arrive[a]}",
                               (a,), t, tuple(paths[a, t].tolist()))
    for t in range(paths.shape[1]):
        _check_pogema_step(grid, flat, arrive, t)


def _check_pogema_step(grid: Grid, flat: IntArray, arrive: IntArray, t: int) -> None:
    """Step ``t``: no shared cell among agents on the map during it; entries in index order."""
    on = np.nonzero(arrive >= t)[0]
    cells = flat[on, t]
    uniq, counts = np.unique(cells, return_counts=True)
    if (counts > 1).any():
        cell = int(uniq[counts > 1][0])
        agents = tuple(int(a) for a in on[cells == cell])
        rc = divmod(cell, grid.width)
        raise VertexConflictError(f"agents {list(agents)} share cell {list(rc)} at step {t}", agents, t, rc)
    if t == 0:
        return
    holder = {int(flat[j, t - 1]): int(j) for j in on}
    for i in on[flat[on, t] != flat[on, t - 1]].tolist():
        j = holder.get(int(flat[i, t]))
        if j is not None and j > i:
            rc = divmod(int(flat[i, t]), grid.width)
            raise IllegalMoveError(f"agent {i} enters cell {list(rc)} at step {t} while agent {j} leaves it: POGEMA moves "
                                   "agents in index order, so the cell is still taken", (i, j), t, rc)


def _check_pogema_outcome(paths: IntArray, goals: IntArray, success: bool | None, steps: int | None) -> None:
    """``steps`` is ``T``; ``success`` means every agent arrived, the last at step ``T``."""
    t_last = paths.shape[1] - 1
    if steps is not None and steps != t_last:
        raise WrongResultError(f"steps: reported {steps} steps but the paths cover {t_last}", step=t_last)
    if success is None:
        return
    arrive = arrival_steps(paths, goals) if t_last > 0 else np.where((paths[:, 0] == goals).all(axis=1), 0, 1)
    done = bool((arrive <= t_last).all())
    last = int(arrive.max()) if arrive.size else 0
    if success and not done:
        off = tuple(int(a) for a in np.nonzero(arrive > t_last)[0])
        raise WrongResultError(f"success: reported success at step {t_last}, but agents {list(off[:10])} never arrived",
                               off, t_last)
    if success and last != t_last:
        raise WrongResultError(f"success: reported success at step {t_last}, but the last agent arrived at step {last}",
                               step=last)
    if not success and done:
        raise WrongResultError(f"success: reported failure, but every agent arrived by step {last}", step=last)


# -- structure ------------------------------------------------------------------------------
def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_coord(value: Any) -> bool:
    return isinstance(value, (list, tuple)) and len(value) == 2 and _is_int(value[0]) and _is_int(value[1])


def _kind(value: Any) -> str:
    """A JSON reader's name for the type of ``value``."""
    names = {bool: "a bool", int: "an integer", float: "a number", str: "a string", list: "a list",
             tuple: "a list", dict: "an object", type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _format_error(field: str, expected: str, value: Any) -> TrajectoryFormatError:
    shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
    return TrajectoryFormatError(f"{field}: expected {expected}, got {_kind(value)} ({shown})")


def _check_fields(doc: Any) -> None:
    """The document is an object with the right format string and every field non-null."""
    if not isinstance(doc, dict):
        raise TrajectoryFormatError(f"trajectory: expected a JSON object, got {_kind(doc)}")
    if "format" not in doc:
        raise TrajectoryFormatError(f"format: missing (expected {TRAJECTORY_FORMAT!r})")
    if doc["format"] != TRAJECTORY_FORMAT:
        raise TrajectoryFormatError(f"format: {doc['format']!r} in the file, expected {TRAJECTORY_FORMAT!r}")
    for key in REQUIRED:
        if key not in doc:
            raise TrajectoryFormatError(f"{key}: missing")
        if doc[key] is None:
            raise TrajectoryFormatError(f"{key}: null")


def _check_types(doc: dict[str, Any]) -> None:
    """Scalar and container types of the top-level fields."""
    if not isinstance(doc["instance"], str):
        raise _format_error("instance", "a string", doc["instance"])
    if not isinstance(doc["success"], bool):
        raise _format_error("success", "true or false", doc["success"])
    for key in ("steps", "max_steps"):
        if not _is_int(doc[key]) or doc[key] < (0 if key == "steps" else 1):
            raise _format_error(key, "a non-negative integer" if key == "steps" else "a positive integer", doc[key])
    for key, kind, expected in (("config", dict, "an object"), ("result", dict, "an object"), ("events", list, "a list")):
        if not isinstance(doc[key], kind):
            raise _format_error(key, expected, doc[key])


def _check_grid(rows: Any) -> Grid:
    """A rectangular, non-empty grid of ``.`` and ``@`` rows."""
    if not isinstance(rows, list) or not rows:
        raise _format_error("grid", "a non-empty list of rows", rows)
    for r, row in enumerate(rows):
        if not isinstance(row, str):
            raise _format_error(f"grid[{r}]", "a string of . and @", row)
        if len(row) != len(rows[0]) or not row:
            raise TrajectoryFormatError(f"grid[{r}]: {len(row)} cells, row 0 has {len(rows[0])}")
        bad = set(row) - MAP_CHARS
        if bad:
            c = min(row.index(ch) for ch in bad)
            raise TrajectoryFormatError(f"grid[{r}]: column {c}: {row[c]!r} is not . or @")
    return Grid.from_rows(rows, source="grid")


def _check_cells(grid: Grid, cells: Any, key: str) -> None:
    """``starts`` or ``goals``: a list of ``[row, col]`` on free cells, no two agents sharing one."""
    if not isinstance(cells, list):
        raise _format_error(key, "a list of [row, col]", cells)
    seen: dict[tuple[int, int], int] = {}
    for a, cell in enumerate(cells):
        if not _is_coord(cell):
            raise _format_error(f"{key}[{a}] (agent {a})", "[row, col] with two integers", cell)
        rc = (int(cell[0]), int(cell[1]))
        if not grid.is_free(rc):
            where = f"outside the {grid.height}x{grid.width} map" if not grid.in_bounds(rc) else "on an obstacle"
            raise TrajectoryFormatError(f"{key}[{a}] (agent {a}): {list(rc)} is {where}", (a,))
        if rc in seen:
            raise TrajectoryFormatError(f"{key}[{a}] (agent {a}): {list(rc)} is also agent {seen[rc]}'s", (seen[rc], a))
        seen[rc] = a


def _check_path_lists(paths: Any, num_agents: int, steps: int) -> None:
    """One path per agent, each ``steps + 1`` ``[row, col]`` integer pairs."""
    if not isinstance(paths, list):
        raise _format_error("paths", "a list (one path per agent)", paths)
    if len(paths) != num_agents:
        raise TrajectoryFormatError(f"paths: {len(paths)} paths for {num_agents} agents (one per start)")
    for a, path in enumerate(paths):
        if not isinstance(path, list):
            raise _format_error(f"paths[{a}] (agent {a})", "a list of [row, col]", path)
        if len(path) != steps + 1:
            raise TrajectoryFormatError(
                f"paths[{a}] (agent {a}): {len(path)} positions, expected steps + 1 = {steps + 1}", (a,), min(len(path), steps),
            )
        for t, cell in enumerate(path):
            if not _is_coord(cell):
                raise TrajectoryFormatError(
                    f"paths[{a}][{t}] (agent {a}, step {t}): expected [row, col] with two integers, got {cell!r}", (a,), t,
                )


def _check_structure(doc: Any) -> Grid:
    """Steps 1 and 2 of the module docstring; returns the grid."""
    _check_fields(doc)
    _check_types(doc)
    grid = _check_grid(doc["grid"])
    _check_cells(grid, doc["starts"], "starts")
    _check_cells(grid, doc["goals"], "goals")
    if not doc["starts"]:
        raise TrajectoryFormatError("starts: no agents")
    if len(doc["goals"]) != len(doc["starts"]):
        raise TrajectoryFormatError(f"goals: {len(doc['goals'])} goals for {len(doc['starts'])} starts")
    _check_path_lists(doc["paths"], len(doc["starts"]), doc["steps"])
    return grid


# -- events and the result block --------------------------------------------------------------
def _parse_event(raw: Any, index: int) -> Event:
    """``events[index]`` read as :meth:`Event.from_json` reads it, any fault a :class:`TrajectoryFormatError`."""
    if isinstance(raw, dict):
        missing = [k for k in EVENT_FIELDS if raw.get(k) is None]
        if missing:
            raise TrajectoryFormatError(f"events[{index}].{missing[0]}: {'missing' if missing[0] not in raw else 'null'}")
        if not isinstance(raw["info"], dict):
            raise _format_error(f"events[{index}].info", "an object", raw["info"])
    try:
        return Event.from_json(raw, index)
    except EventFormatError as exc:
        raise TrajectoryFormatError(str(exc)) from None


def _check_events(events: list[Any], num_agents: int, steps: int) -> None:
    """Each event well formed, starting at a step in ``0..steps``, its groups non-empty sets of agent ids."""
    for i, raw in enumerate(events):
        event = _parse_event(raw, i)
        if not 0 <= event.step <= steps:
            raise TrajectoryFormatError(f"events[{i}].step: {event.step} is outside 0..{steps}", step=event.step)
        for j, group in enumerate(event.groups):
            where, ids = f"events[{i}].groups[{j}].agent_id", group.agent_ids
            bad = [a for a in ids if not 0 <= a < num_agents]
            if not ids or bad:
                shown = f"agent {bad[0]} is not one of the {num_agents} agents" if bad else "no agents"
                raise TrajectoryFormatError(f"{where}: {shown} (event at step {event.step})", tuple(bad[:1]), event.step)
            if len(set(ids)) != len(ids):
                raise TrajectoryFormatError(f"{where}: an agent is listed twice in {list(ids)} (event at step {event.step})",
                                            step=event.step)


def _result_type_ok(key: str, value: Any) -> tuple[bool, str]:
    """Whether ``result[key]`` has its type, and the type's description."""
    if key == "success":
        return isinstance(value, bool), "true or false"
    if key == "instance":
        return isinstance(value, str), "a string"
    if key == "extra":
        return isinstance(value, dict), "an object"
    if key in ("isr", "wall_time"):
        return _is_number(value) and math.isfinite(value) and value >= 0, "a non-negative number"
    if key == "makespan" and value is None:
        return True, ""
    return _is_int(value) and value >= 0, "a non-negative integer"


def _check_result_types(result: dict[str, Any]) -> None:
    for f in fields(EpisodeResult):
        if f.name not in result:
            raise TrajectoryFormatError(f"result.{f.name}: missing")
        value = result[f.name]
        if value is None and f.name not in NULLABLE_RESULT:
            raise TrajectoryFormatError(f"result.{f.name}: null")
        ok, expected = _result_type_ok(f.name, value)
        if not ok:
            raise _format_error(f"result.{f.name}", expected, value)


def _expected_result(doc: dict[str, Any], grid: Grid, paths: IntArray, goals: IntArray) -> EpisodeResult:
    inst = Instance(grid, np.asarray(doc["starts"]), goals, max_steps=doc["max_steps"], name=doc["instance"])
    return EpisodeResult.measure(doc["instance"], paths, goals, lower_bound(inst), doc["events"])


def _same(key: str, found: Any, expected: Any) -> bool:
    if key == "isr":
        return bool(abs(found - expected) <= ISR_TOLERANCE)
    return bool(found == expected and type(found) is type(expected))


def _check_result(doc: dict[str, Any], grid: Grid, paths: IntArray, goals: IntArray) -> None:
    """The ``result`` block against the metrics recomputed from the paths and events."""
    result = doc["result"]
    _check_result_types(result)
    want = _expected_result(doc, grid, paths, goals)
    source = {"lower_bound": "from the grid, starts and goals", "deadlocks": "from the events",
              "deadlocked_agents": "from the events", "involvements": "from the events", "instance": "at the top level"}
    for key in ("instance", "num_agents", "success", "steps", "sum_of_costs", "makespan", "lower_bound", "isr",
                "deadlocks", "deadlocked_agents", "involvements"):
        found, expected = result[key], getattr(want, key)
        if not _same(key, found, expected):
            where = source.get(key, "from the paths")
            raise WrongResultError(f"result.{key}: {json.dumps(found)} in the file, {json.dumps(expected)} {where}",
                                   step=want.steps)
    if result["detection_loops"] < len(doc["events"]):
        raise WrongResultError(f"result.detection_loops: {result['detection_loops']} in the file, but "
                               f"{len(doc['events'])} events were recorded (at most one per loop)")


def _config_type_ok(annotation: str, value: Any) -> bool:
    """Whether ``value`` has the type a :class:`RunConfig` field is annotated with (``int | None``, ...)."""
    kinds = {"int": _is_int, "bool": lambda v: isinstance(v, bool), "str": lambda v: isinstance(v, str),
             "None": lambda v: v is None, "float": lambda v: _is_int(v) or isinstance(v, float)}
    checks = [kinds.get(part.strip()) for part in annotation.split("|")]
    return any(check is None or check(value) for check in checks)


def _check_config(config: dict[str, Any]) -> None:
    """Every :class:`RunConfig` field present with its type, and the settings accepted by ``RunConfig``."""
    for f in fields(RunConfig):
        if f.name not in config and f.name in OPTIONAL_CONFIG:
            continue
        if f.name not in config:
            raise TrajectoryFormatError(f"config.{f.name}: missing")
        if not _config_type_ok(str(f.type), config[f.name]):
            names = {"int": "an integer", "bool": "true or false", "str": "a string", "None": "null", "float": "a number"}
            expected = " or ".join(names.get(part.strip(), part.strip()) for part in str(f.type).split("|"))
            raise _format_error(f"config.{f.name}", expected, config[f.name])
    unknown = sorted(set(config) - {f.name for f in fields(RunConfig)})
    if unknown:
        raise TrajectoryFormatError(f"config.{unknown[0]}: not a setting of this llmdr version")
    try:
        RunConfig(**config)
    except ValueError as exc:
        raise TrajectoryFormatError(f"config: {exc}") from None


def _check_limits(doc: dict[str, Any]) -> None:
    """``steps <= max_steps``; a failed run ends at ``max_steps``; the config's limit agrees."""
    steps, limit = doc["steps"], doc["max_steps"]
    if steps > limit:
        raise WrongResultError(f"steps: {steps} in the file, more than max_steps = {limit}", step=steps)
    if not doc["success"] and steps != limit:
        raise WrongResultError(f"steps: a failed run stopped at step {steps}, before max_steps = {limit}", step=steps)
    configured = doc["config"].get("max_steps")
    if configured is not None and configured != limit:
        raise WrongResultError(f"config.max_steps: {json.dumps(configured)} in the file, max_steps is {limit}")


# -- documents and files ----------------------------------------------------------------------
def _as_array(cells: Any, key: str) -> IntArray:
    try:
        return np.asarray(cells, dtype=np.int64).reshape(-1, 2) if key != "paths" else np.asarray(cells, dtype=np.int64)
    except (OverflowError, ValueError):
        raise TrajectoryFormatError(f"{key}: a coordinate does not fit a 64-bit integer") from None


def _semantics(config: dict[str, Any]) -> str:
    """``config.semantics``, the rules the paths are checked under (``dhc`` when the file has none:
    trajectories written before the setting existed)."""
    value = config.get("semantics", "dhc")
    if value not in SEMANTICS:
        raise TrajectoryFormatError(f"config.semantics: {value!r} is not one of {list(SEMANTICS)}")
    return str(value)


def _prefixed(exc: SolutionError, field: str) -> SolutionError:
    """``exc`` again, its message prefixed with ``FIELD: `` (unless it starts with a field already)."""
    text = str(exc)
    if text.split(":", 1)[0] in ("steps", "success"):
        return exc
    return type(exc)(f"{field}: {text}", exc.agents, exc.step, exc.cell)


def validate_trajectory(doc: Any) -> None:
    """Validate a trajectory document (the ``--out`` JSON of ``llmdr run``) as a whole.

    Args:
        doc: the parsed JSON (see :mod:`llmdr.results` for the format).

    Raises:
        TrajectoryFormatError: a malformed document (format string, missing or null field,
            wrong type, ragged or mismatched lists, bad grid, start or goal).
        IllegalMoveError, VertexConflictError, SwapConflictError: the paths break a rule.
        WrongResultError: ``success``, ``steps`` or the ``result`` block disagree with the
            paths and events, or the step limit is broken.
    """
    grid = _check_structure(doc)
    semantics = _semantics(doc["config"])
    paths, goals = _as_array(doc["paths"], "paths"), _as_array(doc["goals"], "goals")
    try:
        validate_paths(grid, _as_array(doc["starts"], "starts"), goals, paths, doc["success"], doc["steps"], semantics)
    except SolutionError as exc:
        raise _prefixed(exc, "paths") from None
    _check_config(doc["config"])
    _check_limits(doc)
    _check_events(doc["events"], len(doc["starts"]), doc["steps"])
    _check_result(doc, grid, paths, goals)


def read_trajectory(path: str | Path) -> Any:
    """The parsed JSON of a trajectory file; a :class:`TrajectoryFormatError` if unreadable or not JSON."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise TrajectoryFormatError(f"{p}: cannot read the file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise TrajectoryFormatError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise TrajectoryFormatError(f"{p}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise TrajectoryFormatError(f"{p}: JSON nested too deeply") from None


def validate_trajectory_file(path: str | Path) -> dict[str, Any]:
    """Read and validate a trajectory JSON (see :func:`validate_trajectory`).

    Args:
        path: the file.

    Returns:
        The document, once it passed every check.
    """
    doc = read_trajectory(path)
    validate_trajectory(doc)
    return cast(dict[str, Any], doc)  # an object: checked by validate_trajectory
