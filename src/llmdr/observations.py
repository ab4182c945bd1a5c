"""DHC/DCC-style local observations, vectorised over all agents.

Each agent sees a ``(2r+1) x (2r+1)`` window centred on itself (``r`` is the radius,
4 in DHC/DCC, giving 9x9). The channels, in the order an :class:`ObservationSpec` lists
them, are chosen from:

- ``agents``: 1 where another agent stands (the centre, the agent itself, is 0);
- ``obstacles``: 1 on blocked cells; cells outside the map count as blocked unless
  ``outside_is_obstacle=False`` (the original DHC/DCC code pads with free cells);
- ``heuristic_up`` / ``_down`` / ``_left`` / ``_right``: 1 on free cells from which that
  move shortens the BFS distance to the agent's goal (DHC's heuristic map);
- ``distance``: ``(d(cell) - d(centre)) / (2r)`` clipped to ``[-1, 1]``, with ``d`` the
  agent's own BFS distance to goal; 1 on blocked, unreachable and outside cells;
- ``at_goal``: 1 where another agent stands on its own goal;
- ``priority``: +1 / -1 where another agent has a higher / lower PIBT priority than
  the observing agent (needs ``priorities`` in :meth:`ObservationBuilder.observe`).

When the compiled module is built, ``llmdr._lacam.observe`` fills every window in one pass,
reading the heuristic and distance channels off the agents' distance fields as the episode's
:class:`~llmdr.distances.DistanceTable` stores them (no per-agent maps are built). The NumPy
twin (``LLMDR_OBS=python``, bit for bit the same array) computes the per-goal maps (heuristic,
distance, obstacles) once per episode, padded by ``r``, and each step scatters the agents into
one padded map and cuts every window out of strided views.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

from llmdr.distances import UNREACHABLE, DistanceTable, distance_table
from llmdr.grid import Grid
from llmdr.native import native
from llmdr.types import BoolArray, FloatArray, IntArray

Float32Array = npt.NDArray[np.float32]

HEURISTIC_CHANNELS = ("heuristic_up", "heuristic_down", "heuristic_left", "heuristic_right")
STATIC_CHANNELS = (*HEURISTIC_CHANNELS, "distance")  # per agent, fixed for the episode
DYNAMIC_CHANNELS = ("agents", "at_goal", "priority")  # re-scattered every step
CHANNELS = ("agents", "obstacles", *HEURISTIC_CHANNELS, "distance", "at_goal", "priority")

# The observation of the published DHC and DCC code: (6, 9, 9).
DHC_CHANNELS = ("agents", "obstacles", *HEURISTIC_CHANNELS)

_FAR = np.int32(30000)  # stored distance of blocked / unreachable / outside cells
# the compiled observe's channel kinds (llmdr._lacam.observe's plan)
_KINDS = {"agents": 0, "obstacles": 1, **dict.fromkeys(HEURISTIC_CHANNELS, 2), "distance": 3, "at_goal": 4, "priority": 5}


@dataclass(frozen=True)
class ObservationSpec:
    """What an agent observes.

    Attributes:
        radius: the window spans ``2 * radius + 1`` cells each way (DHC/DCC: 4).
        channels: channel names from :data:`CHANNELS`, in input order.
        outside_is_obstacle: mark cells beyond the map edge as obstacles (``False``
            reproduces the original DHC/DCC padding with free cells).
    """

    radius: int = 4
    channels: tuple[str, ...] = field(default=DHC_CHANNELS)
    outside_is_obstacle: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.radius, int) or self.radius < 1:
            raise ValueError(f"radius must be a positive integer, got {self.radius!r}")
        object.__setattr__(self, "channels", tuple(self.channels))
        unknown = [c for c in self.channels if c not in CHANNELS]
        if unknown:
            raise ValueError(f"unknown observation channels {unknown}; known: {', '.join(CHANNELS)}")
        if len(set(self.channels)) != len(self.channels) or not self.channels:
            raise ValueError(f"channels must be a non-empty list without repeats, got {list(self.channels)}")

    @property
    def size(self) -> int:
        """Window side ``2 * radius + 1``."""
        return 2 * self.radius + 1

    @property
    def shape(self) -> tuple[int, int, int]:
        """Per-agent observation shape ``(channels, size, size)``."""
        return (len(self.channels), self.size, self.size)

    def to_metadata(self) -> dict[str, str]:
        """String key-value pairs to store beside a model (e.g. ONNX ``metadata_props``)."""
        return {
            "llmdr.radius": str(self.radius),
            "llmdr.channels": ",".join(self.channels),
            "llmdr.outside_is_obstacle": "1" if self.outside_is_obstacle else "0",
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, str], default: ObservationSpec | None = None) -> ObservationSpec:
        """Inverse of :meth:`to_metadata`; missing keys fall back to ``default`` (DHC layout)."""
        base = default or cls()
        radius = int(meta.get("llmdr.radius", base.radius))
        channels = tuple(c.strip() for c in meta["llmdr.channels"].split(",")) if "llmdr.channels" in meta else base.channels
        outside = meta.get("llmdr.outside_is_obstacle", "1" if base.outside_is_obstacle else "0") == "1"
        return cls(radius, channels, outside)


def heuristic_maps(fields: npt.NDArray[np.int32], obstacles: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """DHC's heuristic maps: where each move shortens the distance to goal.

    Args:
        fields: ``(num_agents, height, width)`` BFS distances, blocked = ``UNREACHABLE``.
        obstacles: ``(height, width)`` True where blocked.

    Returns:
        ``(num_agents, 4, height, width)`` bool, channels up, down, left, right; False on
        blocked cells and at the map edge in the direction of the edge.
    """
    n, h, w = fields.shape
    out = np.zeros((n, 4, h, w), dtype=bool)
    out[:, 0, 1:, :] = fields[:, :-1, :] < fields[:, 1:, :]
    out[:, 1, :-1, :] = fields[:, 1:, :] < fields[:, :-1, :]
    out[:, 2, :, 1:] = fields[:, :, :-1] < fields[:, :, 1:]
    out[:, 3, :, :-1] = fields[:, :, 1:] < fields[:, :, :-1]
    out &= ~obstacles[None, None]
    return out


MemoIndex = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # a memo's (store, keys, table, outputs)


@dataclass(frozen=True)
class KnownWindows:
    """What :meth:`ObservationBuilder.observe_known` found and left.

    Attributes:
        raw: ``(num_agents, width)`` float64 outputs, filled in for the agents found in either memo.
        windows: ``(k, C, S, S)`` the windows found in neither, to evaluate; ``window_agents`` their agents,
            ``window_hashes`` their hashes (for the window memo's ``put``, keys: the windows' bytes).
        agents: the agents not found by key (a superset of ``window_agents``); ``keys`` ``(m, key_bytes)`` uint8
            and ``key_hashes`` their keys (for the key memo's ``put``, with their outputs once all are known).
    """

    raw: FloatArray
    windows: Float32Array
    window_agents: IntArray
    window_hashes: np.ndarray
    agents: IntArray
    keys: np.ndarray
    key_hashes: np.ndarray


class ObservationBuilder:
    """Builds every agent's window each step for one episode.

    Args:
        spec: what to observe (default: the DHC layout, radius 4).

    Call :meth:`reset` once per episode, then :meth:`observe` every step.
    """

    def __init__(self, spec: ObservationSpec | None = None) -> None:
        self.spec = spec or ObservationSpec()
        self._static_names = [c for c in STATIC_CHANNELS if c in self.spec.channels]
        wanted = [c for c in DYNAMIC_CHANNELS if c in self.spec.channels]
        # row 0 always holds agent presence: at_goal and priority are masked by it
        self._dynamic_rows = ["agents", *(c for c in wanted if c != "agents")] if wanted else []
        self._plan = np.array([(_KINDS[c], HEURISTIC_CHANNELS.index(c) if c in HEURISTIC_CHANNELS else 0)
                               for c in self.spec.channels], dtype=np.int64)  # (channels, 2) for the compiled path
        self.num_agents = 0

    def reset(self, grid: Grid, goals: IntArray, fields: npt.NDArray[np.int32] | DistanceTable | None = None) -> None:
        """Start an episode.

        Args:
            grid: the map.
            goals: ``(num_agents, 2)`` goal cells.
            fields: the BFS distances to the goals: a :class:`~llmdr.distances.DistanceTable` of them (read
                as it stores them, no copy), or ``(num_agents, height, width)`` int32 (``UNREACHABLE`` where
                blocked or unreachable); ``None``: the shared table of ``goals`` (the distance cache).
        """
        r = self.spec.radius
        goals = np.asarray(goals, dtype=np.int64).reshape(-1, 2)
        if fields is None:
            fields = distance_table(grid, goals)
        if isinstance(fields, DistanceTable):
            self._fields, self._unreachable = fields.stored()
        else:
            self._fields, self._unreachable = np.ascontiguousarray(fields, dtype=np.int32), int(UNREACHABLE)
        if self._fields.size != len(goals) * grid.height * grid.width:
            raise ValueError(f"fields of shape {self._fields.shape} for {len(goals)} goals on a {grid.height}x{grid.width} map")
        self._fields = self._fields.reshape(len(goals), grid.height * grid.width)
        self.grid = grid
        self.num_agents = len(goals)
        self.goal_flat = (goals[:, 0] + r) * (grid.width + 2 * r) + goals[:, 1] + r  # in padded coords
        self.padded_shape = (grid.height + 2 * r, grid.width + 2 * r)
        pad = ((r, r), (r, r))
        self._obstacles = np.pad(grid.obstacles.astype(np.float32), pad, constant_values=float(self.spec.outside_is_obstacle))
        self._static: npt.NDArray[np.int16] | None = None  # the NumPy twin's per-agent maps, built on its first call
        self._dynamic = np.zeros((len(self._dynamic_rows), *self.padded_shape), dtype=np.float32)
        self._occupied = np.zeros(self.padded_shape, dtype=np.int32)  # the compiled path's scratch, kept zero

    def _int32_fields(self) -> npt.NDArray[np.int32]:
        """``(num_agents, height, width)`` int32 fields, ``UNREACHABLE`` where blocked or unreachable."""
        f = self._fields.astype(np.int32)
        if self._unreachable != int(UNREACHABLE):
            f[self._fields >= self._unreachable] = UNREACHABLE
        return f.reshape(self.num_agents, self.grid.height, self.grid.width)

    def _numpy_static_maps(self, grid: Grid, fields: npt.NDArray[np.int32]) -> npt.NDArray[np.int16]:
        """``(num_agents, H + 2r, W + 2r, k)`` int16: the NumPy twin's heuristic bits and raw distances per agent
        (``_FAR`` where blocked, unreachable or outside), channel last."""
        r = self.spec.radius
        n = len(fields)
        out = np.zeros((n, *self.padded_shape, len(self._static_names)), dtype=np.int16)
        heur = heuristic_maps(fields, grid.obstacles) if any(c in HEURISTIC_CHANNELS for c in self._static_names) else None
        for k, name in enumerate(self._static_names):
            if name == "distance":
                d = np.where(fields >= UNREACHABLE, _FAR, np.minimum(fields, _FAR - 1))
                out[..., k] = _FAR
                out[:, r:-r, r:-r, k] = d
            else:
                assert heur is not None
                out[:, r:-r, r:-r, k] = heur[:, HEURISTIC_CHANNELS.index(name)]
        return out

    def observe(self, positions: IntArray, priorities: FloatArray | None = None,
                visible: BoolArray | None = None) -> Float32Array:
        """Every agent's window.

        Args:
            positions: ``(num_agents, 2)`` current cells.
            priorities: ``(num_agents,)`` PIBT priorities; required by the ``priority`` channel.
            visible: ``(num_agents,)`` the agents others see (``None``: all); under POGEMA's rules an
                agent that has left the map is seen by no one.

        Returns:
            ``(num_agents, channels, 2r+1, 2r+1)`` float32 in the spec's channel order.
        """
        positions = self._checked_positions(positions, priorities)
        module = native("LLMDR_OBS")
        if module is not None and self.num_agents:
            return self._compiled_observe(module, positions, priorities, visible)[0]
        return self._numpy_observe(positions, priorities, visible)

    @property
    def key_bytes(self) -> int:
        """Bytes of the key :meth:`observe_known` gives a window: what the window is made of."""
        return 4 * (4 + self.spec.size**2)

    @property
    def window_bytes(self) -> int:
        """Bytes of one agent's window."""
        return 4 * len(self.spec.channels) * self.spec.size**2

    def observe_known(self, positions: IntArray, priorities: FloatArray | None, visible: BoolArray | None,
                      known: MemoIndex | None, seen: MemoIndex | None) -> KnownWindows | None:
        """:meth:`observe` for the agents whose output two memos lack (compiled only).

        An agent is first looked up in ``known`` by its key: what its window is made of in this episode (the
        agent, thus its field; its cell; the sign of its priority; and for each agent drawn in its window that
        cell, whether the agent is on its goal and the sign of their priority difference, each only where its
        channel is observed), so equal keys mean equal windows. For the agents not known, the window is built
        and looked up in ``seen`` by its bytes; the windows seen in neither are returned, to be evaluated.

        Args:
            positions, priorities, visible: as :meth:`observe`.
            known: a memo's ``(store, keys, table, outputs)`` over keys of :attr:`key_bytes`
                (:meth:`llmdr.learned.window_memo.WindowMemo.index`).
            seen: the same over windows of :attr:`window_bytes`, or ``None``.

        Returns:
            ``None`` without the compiled module or ``known``; else the :class:`KnownWindows`.
        """
        module = native("LLMDR_OBS")
        if module is None or known is None or not self.num_agents:
            return None
        n = self.num_agents
        raw = np.empty((n, known[3].shape[1]))
        kmiss, wmiss = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        keys, khash, whash = np.empty((n, self.key_bytes), dtype=np.uint8), np.empty(n, dtype=np.uint64), np.empty(n, dtype=np.uint64)
        out, (kd, kw) = self._compiled_observe(module, self._checked_positions(positions, priorities), priorities, visible,
                                               known, seen, (raw, kmiss, wmiss, keys, khash, whash))
        return KnownWindows(raw, out[:kw], wmiss[:kw], whash[:kw], kmiss[:kd], keys[:kd], khash[:kd])

    def _checked_positions(self, positions: IntArray, priorities: FloatArray | None) -> IntArray:
        if self.num_agents == 0 and len(positions):
            raise RuntimeError("ObservationBuilder.observe called before reset")
        positions = np.asarray(positions, dtype=np.int64)
        if positions.shape != (self.num_agents, 2):
            raise ValueError(f"positions must have shape ({self.num_agents}, 2), got {positions.shape}")
        if "priority" in self.spec.channels and priorities is None:
            raise ValueError("the 'priority' channel needs priorities")
        return positions

    def _compiled_observe(self, module: ModuleType, positions: IntArray, priorities: FloatArray | None,
                          visible: BoolArray | None, *memos: Any) -> tuple[Float32Array, Any]:
        """:meth:`_numpy_observe` in C (``llmdr._lacam.observe``), bit for bit the same array, and what the call
        returns (with :meth:`observe_known`'s ``memos``: the counts of agents not found)."""
        out = np.empty((self.num_agents, *self.spec.shape), dtype=np.float32)
        prio = None if priorities is None else np.ascontiguousarray(priorities, dtype=np.float32)
        shown = None if visible is None else np.ascontiguousarray(visible, dtype=bool)
        found = module.observe(self._obstacles, self._fields, self._unreachable, self.grid.width, self.spec.radius, self._plan,
                               np.ascontiguousarray(positions), self.goal_flat, prio, shown, self._occupied, out, *memos)
        return out, found

    def _numpy_observe(self, positions: IntArray, priorities: FloatArray | None,
                       visible: BoolArray | None) -> Float32Array:
        """The NumPy path: windows cut out of strided views of the padded maps."""
        h, w = self.padded_shape[0] - 2 * self.spec.radius, self.padded_shape[1] - 2 * self.spec.radius
        if len(positions) and (positions.min() < 0 or positions[:, 0].max() >= h or positions[:, 1].max() >= w):
            raise ValueError(f"positions must lie on the {h}x{w} map")
        s = self.spec.size
        rows, cols = positions[:, 0], positions[:, 1]  # top-left corner of each window in padded coords
        parts: dict[str, np.ndarray] = {}
        if "obstacles" in self.spec.channels:
            parts["obstacles"] = sliding_window_view(self._obstacles, (s, s))[rows, cols]
        if self._static_names:
            if self._static is None:
                self._static = self._numpy_static_maps(self.grid, self._int32_fields())
            static = sliding_window_view(self._static, (s, s), axis=(1, 2))[np.arange(self.num_agents), rows, cols]
            parts.update(self._static_parts(static))
        if self._dynamic_rows:
            parts.update(self._dynamic_parts(positions, priorities, visible))
        out = np.empty((self.num_agents, *self.spec.shape), dtype=np.float32)
        for k, name in enumerate(self.spec.channels):
            out[:, k] = parts[name]
        return out

    def _static_parts(self, static: npt.NDArray[np.int16]) -> dict[str, np.ndarray]:
        r = self.spec.radius
        parts: dict[str, np.ndarray] = {}
        for k, name in enumerate(self._static_names):
            win = static[:, k]
            if name == "distance":
                d = win.astype(np.float32)
                centre = d[:, r, r][:, None, None]
                rel = np.clip((d - centre) / (2 * r), -1.0, 1.0)
                parts[name] = np.where(win >= _FAR, np.float32(1.0), rel)
            else:
                parts[name] = win
        return parts

    def _dynamic_parts(self, positions: IntArray, priorities: FloatArray | None,
                       visible: BoolArray | None = None) -> dict[str, np.ndarray]:
        """Scatter agents into the padded dynamic maps, cut the windows, then clear those cells again."""
        s, r = self.spec.size, self.spec.radius
        pr, pc = positions[:, 0] + r, positions[:, 1] + r
        values: dict[str, np.ndarray] = {"agents": np.ones(self.num_agents, np.float32)}
        if "at_goal" in self._dynamic_rows:
            values["at_goal"] = (pr * self.padded_shape[1] + pc == self.goal_flat).astype(np.float32)
        if "priority" in self._dynamic_rows:  # :meth:`observe` checked that priorities were given
            values["priority"] = np.asarray(priorities, dtype=np.float32)
        seen = slice(None) if visible is None else np.asarray(visible, dtype=bool)  # agents that left are not drawn
        for k, name in enumerate(self._dynamic_rows):
            self._dynamic[k, pr[seen], pc[seen]] = values[name][seen]
        win = sliding_window_view(self._dynamic, (s, s), axis=(1, 2))[:, positions[:, 0], positions[:, 1]]  # (k, N, s, s)
        self._dynamic[:, pr, pc] = 0.0
        agents = win[0]
        agents[:, r, r] = 0.0
        parts = {"agents": agents}
        if "at_goal" in self._dynamic_rows:
            parts["at_goal"] = win[self._dynamic_rows.index("at_goal")] * agents
        if "priority" in self._dynamic_rows:
            own = values["priority"][:, None, None]
            parts["priority"] = np.sign(win[self._dynamic_rows.index("priority")] - own) * agents
        return parts
