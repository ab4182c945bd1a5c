"""The inputs of the team networks: PRIMAL's and SACHA's observations, each architecture's step interface
(:class:`TeamArch`) and its input builder (:class:`TeamInputs`); numpy only, so that the ONNX policies run without torch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llmdr.distances import UNREACHABLE, distance_fields
from llmdr.instance import Instance
from llmdr.learned.net_policy import one_hot
from llmdr.observations import DHC_CHANNELS, ObservationBuilder, ObservationSpec
from llmdr.types import IntArray


class PrimalObservation:
    """PRIMAL's per-agent view, vectorised over agents.

    Channels of the ``(4, V, V)`` view whose top-left corner is ``position - V // 2``:
    0 agent positions (itself and the others), 1 its own goal, 2 the goals of the other
    agents in view (a goal outside the view is drawn on the view cell nearest to it), 3
    obstacles (cells outside the map count as obstacles). The goal vector is the unit vector
    ``(d_row, d_col) / |d|`` towards the goal and ``|d|`` (Euclidean).
    """

    def __init__(self, view: int = 10) -> None:
        self.view = view

    def reset(self, instance: Instance) -> None:
        v = self.view
        self.goals = np.asarray(instance.goals, dtype=np.int64)
        self.obstacles = np.pad(instance.grid.obstacles.astype(np.float32), v, constant_values=1.0)

    def observe(self, positions: IntArray) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """``(N, 4, V, V)`` views and ``(N, 3)`` goal vectors."""
        v, n = self.view, len(positions)
        top = positions - v // 2  # (N, 2) map coords of each view's corner
        out = np.zeros((n, 4, v, v), dtype=np.float32)
        rows = top[:, 0, None] + np.arange(v) + v  # padded coords
        cols = top[:, 1, None] + np.arange(v) + v
        out[:, 3] = self.obstacles[rows[:, :, None], cols[:, None, :]]
        rel = positions[None, :, :] - top[:, None, :]  # [i, j]: agent j in i's view coords
        seen = ((rel >= 0) & (rel < v)).all(axis=2)
        i, j = np.nonzero(seen)
        out[i, 0, rel[i, j, 0], rel[i, j, 1]] = 1.0
        own = self.goals - top
        inside = ((own >= 0) & (own < v)).all(axis=1)
        out[np.nonzero(inside)[0], 1, own[inside, 0], own[inside, 1]] = 1.0
        others = seen & ~np.eye(n, dtype=bool)
        i, j = np.nonzero(others)
        cell = np.clip(self.goals[j] - top[i], 0, v - 1)
        out[i, 2, cell[:, 0], cell[:, 1]] = 1.0
        return out, goal_vectors(positions, self.goals)


def goal_vectors(positions: IntArray, goals: IntArray) -> npt.NDArray[np.float32]:
    """``(N, 3)``: ``(d_row, d_col) / |d|`` and ``|d|`` (``(0, 0, 0)`` on the goal)."""
    d = (goals - positions).astype(np.float64)
    mag = np.sqrt((d**2).sum(axis=1))
    unit = d / np.where(mag > 0, mag, 1.0)[:, None]
    return np.concatenate((unit, mag[:, None]), axis=1).astype(np.float32)


SACHA_HEURISTICS = ("map", "view")


class SachaObservation:
    """SACHA's ``(N, K, 3, S, S)`` slots (see the module docstring), vectorised over agents.

    Two scalings of the heuristic channel (the slot agent's BFS distance to *its* goal, seen through the
    observer's window):

    * ``map`` (published): the distance divided by ``max(height, width) ** 2``, 1 where unreachable or outside
      the map. Neighbouring cells differ by ``1 / max(height, width) ** 2`` (0.0002 on a 64x64 map).
    * ``view`` (llmdr's trained weights): the distance minus the distance at the observer's own cell, divided by
      the window's width ``2 * radius``, clipped to ``[-1, 1]``; 1 where unreachable or outside the map. The
      same information at a scale a network can read at any map size.

    Cells outside the map are obstacles. Empty slots (fewer than ``K`` agents in view) are zeros.
    """

    def __init__(self, radius: int = 4, k_obs: int = 3, heuristic: str = "map") -> None:
        if heuristic not in SACHA_HEURISTICS:
            raise ValueError(f"SACHA heuristic must be one of {SACHA_HEURISTICS}, got {heuristic!r}")
        self.radius, self.k_obs, self.heuristic_kind = radius, k_obs, heuristic

    def reset(self, instance: Instance) -> None:
        r, grid = self.radius, instance.grid
        fields = distance_fields(grid, [tuple(g) for g in instance.goals.tolist()])
        if self.heuristic_kind == "map":
            scale = float(max(grid.height, grid.width) ** 2)
            heur = np.where(fields >= UNREACHABLE, 1.0, fields / scale).astype(np.float32)
            pad = 1.0
        else:
            heur = np.where(fields >= UNREACHABLE, np.inf, fields).astype(np.float32)
            pad = np.inf
        self.heuristic = np.pad(heur, ((0, 0), (r, r), (r, r)), constant_values=pad)
        self.obstacles = np.pad(grid.obstacles.astype(np.float32), r, constant_values=1.0)

    def observed(self, positions: IntArray) -> tuple[IntArray, npt.NDArray[np.bool_]]:
        """``(N, K)`` slot agents (nearest in view by Manhattan distance, ties by index) and ``(N, K)`` filled."""
        diff = np.abs(positions[:, None, :] - positions[None, :, :])
        in_view = (diff <= self.radius).all(axis=2)
        dist = np.where(in_view, diff.sum(axis=2), np.iinfo(np.int64).max)
        order = np.argsort(dist, axis=1, kind="stable")[:, : self.k_obs]
        filled = np.take_along_axis(in_view, order, axis=1)
        short = self.k_obs - order.shape[1]  # a team smaller than K
        if short > 0:
            order, filled = np.pad(order, ((0, 0), (0, short))), np.pad(filled, ((0, 0), (0, short)))
        return order, filled

    def observe(self, positions: IntArray) -> npt.NDArray[np.float32]:
        """``(N, K, 3, S, S)`` float32 slots."""
        r = self.radius
        s, n = 2 * r + 1, len(positions)
        rows = positions[:, 0, None] + np.arange(s)  # padded coords of each window
        cols = positions[:, 1, None] + np.arange(s)
        slot, filled = self.observed(positions)
        out = np.zeros((n, self.k_obs, 3, s, s), dtype=np.float32)
        window = self.obstacles[rows[:, :, None], cols[:, None, :]]  # (N, S, S)
        out[:, :, 0] = window[:, None]
        i, k = np.nonzero(filled)
        j = slot[i, k]
        rel = positions[j] - positions[i] + r
        out[i, k, 1, rel[:, 0], rel[:, 1]] = 1.0
        heur = self.heuristic[j[:, None, None], rows[i][:, :, None], cols[i][:, None, :]]
        if self.heuristic_kind == "view":
            centre = self.heuristic[j, positions[i, 0] + r, positions[i, 1] + r]
            with np.errstate(invalid="ignore"):  # inf - inf: the observer's own cell is unreachable from j's goal
                diff = (heur - centre[:, None, None]) / (2 * r)
            heur = np.where(np.isfinite(diff), np.clip(diff, -1.0, 1.0), 1.0).astype(np.float32)
        out[i, k, 2] = heur
        out[:, :, 0] *= filled[:, :, None, None]
        return out


# -- what each team network's step takes (names of its ONNX inputs and state) ------------------


@dataclass(frozen=True)
class TeamArch:
    """One team architecture's step interface, shared by its torch step module and its ONNX graph.

    Attributes:
        name: ``dhc``, ``dcc``, ``primal``, ``sacha`` or ``eph``.
        label: the paper's name of the architecture (``DHC``, ...).
        inputs: per-step inputs, each ``(N, ...)``: ``obs`` windows / slots, ``view`` and ``goal``
            (PRIMAL), ``last`` (one-hot previous action, network order), ``positions`` (int64 cells).
        states: the recurrent state carried between steps, each ``(N, size)`` (zeros at the start).
        actions: the network's action order.
    """

    name: str
    label: str
    inputs: tuple[str, ...]
    states: tuple[str, ...]
    actions: tuple[str, ...]


_UDLRS = ("up", "down", "left", "right", "stay")
TEAM_ARCHS: dict[str, TeamArch] = {
    "dhc": TeamArch("dhc", "DHC", ("obs", "positions"), ("hidden",), ("stay", "up", "down", "left", "right")),
    "dcc": TeamArch("dcc", "DCC", ("obs", "last", "positions"), ("hidden",), _UDLRS),
    "primal": TeamArch("primal", "PRIMAL", ("view", "goal"), ("h", "c"), ("stay", "right", "down", "left", "up")),
    "sacha": TeamArch("sacha", "SACHA", ("obs", "positions"), ("hidden",), _UDLRS),
    "eph": TeamArch("eph", "EPH", ("obs", "last", "positions"), ("hidden",), _UDLRS),
}


class TeamInputs:
    """Builds a team network's per-step inputs (numpy) from the environment.

    Args:
        arch: the architecture.
        radius: window radius (DHC, DCC, EPH, SACHA) or, for PRIMAL, the side of its view.
        k_obs: SACHA's slots per agent.
        heuristic: SACHA's heuristic scaling (:class:`SachaObservation`).
    """

    def __init__(self, arch: TeamArch, radius: int = 4, k_obs: int = 3, heuristic: str = "map") -> None:
        self.arch = arch
        if arch.name == "primal":
            self.primal = PrimalObservation(radius)
        elif arch.name == "sacha":
            self.sacha = SachaObservation(radius, k_obs, heuristic)
        else:
            self.builder = ObservationBuilder(ObservationSpec(radius, DHC_CHANNELS, outside_is_obstacle=False))

    def reset(self, instance: Instance) -> None:
        """Per-episode maps (distance fields, padded obstacles)."""
        if self.arch.name == "primal":
            self.primal.reset(instance)
        elif self.arch.name == "sacha":
            self.sacha.reset(instance)
        else:
            self.builder.reset(instance.grid, instance.goals)  # the goals' shared distance table, read as stored

    def build(self, positions: IntArray, previous: IntArray) -> dict[str, np.ndarray]:
        """The inputs named by ``arch.inputs``.

        Args:
            positions: ``(N, 2)`` current cells.
            previous: ``(N,)`` previous actions in the network's order (-1: none).
        """
        if self.arch.name == "primal":
            view, goal = self.primal.observe(positions)
            return {"view": view, "goal": goal}
        pos = np.ascontiguousarray(positions, dtype=np.int64)
        if self.arch.name == "sacha":
            return {"obs": self.sacha.observe(positions), "positions": pos}
        feed: dict[str, np.ndarray] = {"obs": self.builder.observe(positions), "positions": pos}
        if "last" in self.arch.inputs:
            feed["last"] = one_hot(previous)
        return feed
