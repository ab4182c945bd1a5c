"""The scene model shared by every renderer: a trajectory read once, queried per step.

A :class:`Scene` holds the map, the agents' paths and the resolution windows of an
episode (one per detection event of the trajectory file, see :mod:`llmdr.results`).
Renderers ask it where the agents are at a step, who has arrived, which window is
open and which role each agent plays in it; nothing here draws.

A window covers the steps ``[step, step + resolved_steps]`` of its event. When two
windows share a boundary step the later one owns it. Roles are those recorded at the
window's first step (a lead that arrives hands over; the event keeps the first roles).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.errors import TrajectoryFormatError
from llmdr.events import Event, EventFormatError
from llmdr.results import TRAJECTORY_FORMAT
from llmdr.types import BoolArray, IntArray


@dataclass(frozen=True)
class Window:
    """One resolution window: the steps during which a detection's groups were resolved.

    Attributes:
        index: the event's position in the trajectory's ``events`` list.
        start: first step (positions before the first resolved move).
        end: last step (positions after the last resolved move), ``start + resolved_steps``.
        loop: the detection loop that found the deadlock.
        groups: agent ids of each deadlock group.
        solutions: each group's strategy, ``leader`` or ``radiation``.
        roles: agent id -> role (``lead``, ``radiate``, ``free``, ``yield``) at ``start``.
        decided_by: who detected the deadlock, e.g. ``rules`` or ``llm``.
    """

    index: int
    start: int
    end: int
    loop: int
    groups: tuple[tuple[int, ...], ...]
    solutions: tuple[str, ...]
    roles: dict[int, str]
    decided_by: str

    def agents(self) -> list[int]:
        """Every agent of every group, sorted."""
        return sorted({a for g in self.groups for a in g})


@dataclass(frozen=True, eq=False)
class Scene:
    """An episode ready to draw.

    Attributes:
        name: the instance name.
        blocked: ``(height, width)`` bool, True where the cell is an obstacle.
        paths: ``(num_agents, num_steps + 1, 2)`` int, ``(row, col)`` of each agent at each step.
        goals: ``(num_agents, 2)`` int, ``(row, col)``.
        windows: the resolution windows, ordered by start step.
        success: whether every agent was on its goal at the end.
        method: the run's method (``base``, ``llmdr``, ...), for captions.
    """

    name: str
    blocked: BoolArray
    paths: IntArray
    goals: IntArray
    windows: tuple[Window, ...]
    success: bool
    method: str = ""

    @property
    def num_agents(self) -> int:
        return int(self.paths.shape[0])

    @property
    def num_steps(self) -> int:
        """T: the last step index (paths hold ``T + 1`` positions)."""
        return int(self.paths.shape[1]) - 1

    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    def clamp(self, step: int) -> int:
        """``step`` limited to ``0..num_steps``."""
        return max(0, min(int(step), self.num_steps))

    def positions(self, step: int) -> IntArray:
        """``(num_agents, 2)`` positions at ``step`` (clamped)."""
        return self.paths[:, self.clamp(step), :]

    @cached_property
    def arrived(self) -> BoolArray:
        """``(num_agents, num_steps + 1)`` bool: agent on its goal at each step."""
        return np.asarray((self.paths == self.goals[:, None, :]).all(axis=2), dtype=np.bool_)

    @cached_property
    def arrival_steps(self) -> IntArray:
        """``(num_agents,)``: the step from which each agent stays on its goal, -1 if it never does."""
        off = ~self.arrived
        last_off = np.where(off.any(axis=1), off.shape[1] - 1 - np.argmax(off[:, ::-1], axis=1), -1)
        return np.where(last_off >= self.num_steps, -1, last_off + 1).astype(np.int64)

    @cached_property
    def window_index(self) -> IntArray:
        """``(num_steps + 1,)``: the index into ``windows`` open at each step, -1 where none."""
        idx = np.full(self.num_steps + 1, -1, dtype=np.int64)
        for i, w in enumerate(self.windows):
            lo, hi = self.clamp(w.start), self.clamp(w.end)
            idx[lo : hi + 1] = i
        return idx

    def window_at(self, step: int) -> Window | None:
        """The window open at ``step``, or ``None``."""
        i = int(self.window_index[self.clamp(step)])
        return self.windows[i] if i >= 0 else None



def load_document(path: str | Path) -> dict[str, Any]:
    """Read a trajectory JSON file (as written by ``llmdr run --out``)."""
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise TrajectoryFormatError(f"{path}: not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise TrajectoryFormatError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def scene_from_dict(doc: dict[str, Any]) -> Scene:
    """Build a :class:`Scene` from a trajectory document.

    Raises:
        TrajectoryFormatError: a required field is missing or has the wrong shape.
    """
    fmt = doc.get("format", TRAJECTORY_FORMAT)
    if fmt != TRAJECTORY_FORMAT:
        raise TrajectoryFormatError(f"unsupported trajectory format {fmt!r}, expected {TRAJECTORY_FORMAT!r}")
    for key in ("grid", "goals", "paths"):
        if key not in doc:
            raise TrajectoryFormatError(f"trajectory has no {key!r} field")
    blocked = _blocked(doc["grid"])
    paths = _paths(doc["paths"])
    goals = np.asarray(doc["goals"], dtype=np.int64).reshape(-1, 2)
    if goals.shape[0] != paths.shape[0]:
        raise TrajectoryFormatError(f"{goals.shape[0]} goals for {paths.shape[0]} agents")
    windows = tuple(sorted((_window(i, e) for i, e in enumerate(doc.get("events") or [])), key=lambda w: w.start))
    method = str((doc.get("config") or {}).get("method", ""))
    return Scene(str(doc.get("instance", "episode")), blocked, paths, goals, windows, bool(doc.get("success")), method)


def load_scene(path: str | Path) -> Scene:
    """Read a trajectory file into a :class:`Scene`."""
    return scene_from_dict(load_document(path))


def _blocked(rows: Any) -> BoolArray:
    if not isinstance(rows, list) or not rows or len({len(r) for r in rows}) != 1:
        raise TrajectoryFormatError("'grid' must be a non-empty list of equally long strings")
    return np.array([[ch not in ".GS" for ch in row] for row in rows], dtype=bool)


def _paths(paths: Any) -> IntArray:
    try:
        arr = np.asarray(paths, dtype=np.int64)
    except ValueError:
        raise TrajectoryFormatError("'paths' must give every agent the same number of [row, col] steps") from None
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[1] == 0:
        raise TrajectoryFormatError(f"'paths' must have shape (agents, steps + 1, 2), got {arr.shape}")
    return arr


def _window(index: int, doc: Any) -> Window:
    try:
        event = Event.from_json(doc, index)
    except EventFormatError as exc:
        raise TrajectoryFormatError(str(exc)) from None
    return Window(
        index=index,
        start=event.step,
        end=event.step + event.resolved_steps,
        loop=event.loop,
        groups=tuple(g.agent_ids for g in event.groups),
        solutions=tuple(g.strategy.value for g in event.groups),
        roles={a: r.value for a, r in event.roles.items()},
        decided_by=event.decided_by,
    )
