"""EPH's inference tricks (Tang et al., IROS 2024), numpy only: value-based tie-breaking, hybrid guidance, escape.

All off is EPH*, the network alone, as in the paper's Table 1; see :mod:`llmdr.learned.eph` for what each
trick does. The torch policy (:class:`~llmdr.learned.eph.EphPolicy`) and the ONNX policy
(:mod:`llmdr.learned.team_onnx`) both apply them to the network's Q-values.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from llmdr.errors import PolicyError
from llmdr.types import FloatArray, IntArray

ASTAR_KINDS = ("agents", "finished", "none")  # EPH's astar_type 1, 2, 3: which agents block the path


@dataclass(frozen=True)
class EphTricks:
    """EPH's inference tricks (all off: EPH*).

    Attributes:
        tie_break: value-based tie-breaking of colliding moves.
        hybrid: hybrid guidance: a shortest-path step for agents with no unfinished agent near.
        active_radius: "near" for ``hybrid`` (EPH's ``active_agent_radius``, 4).
        hybrid_astar: which agents block hybrid paths: ``agents``, ``finished`` (EPH's default) or ``none``.
        escape: the advanced escape policy for oscillating agents.
        escape_astar: which agents block escape paths (``finished``).
    """

    tie_break: bool = False
    hybrid: bool = False
    active_radius: int = 4
    hybrid_astar: str = "finished"
    escape: bool = False
    escape_astar: str = "finished"

    def __post_init__(self) -> None:
        for name in ("hybrid_astar", "escape_astar"):
            if getattr(self, name) not in ASTAR_KINDS:
                raise PolicyError(f"EPH {name} must be one of {', '.join(ASTAR_KINDS)}, got {getattr(self, name)!r}")
        if self.active_radius < 1:
            raise PolicyError(f"EPH active_radius must be >= 1, got {self.active_radius}")

    @property
    def any(self) -> bool:
        return self.tie_break or self.hybrid or self.escape


EPH_FULL = EphTricks(tie_break=True, hybrid=True, escape=True)  # the published EPH's single-solver setting


@dataclass
class EphWorld:
    """What the tricks read: the map's neighbour table, the goals and every agent's distance field."""

    neighbours: IntArray  # (H * W, 5) flat neighbour per ``Action``, -1 if blocked or off the map
    width: int
    goals: IntArray  # (N, 2)
    fields: np.ndarray  # (N, H, W) BFS distances to each goal


def promote(probs: FloatArray, chosen: IntArray) -> FloatArray:
    """``probs`` with each row's top probability swapped onto ``chosen`` (``(N, 5)``, ``(N,)`` in ``Action`` order)."""
    out = probs.copy()
    rows = np.arange(len(probs))
    top = np.argmax(probs, axis=1)
    out[rows, top], out[rows, chosen] = probs[rows, chosen], probs[rows, top]
    return out


# -- the tricks, in ``Action`` order (q columns: stay, up, down, left, right) ------------------


def eph_actions(q: FloatArray, positions: IntArray, history: IntArray, world: EphWorld, tricks: EphTricks) -> IntArray:
    """EPH's step inference: the network's greedy actions changed by hybrid guidance, tie-breaking and escape.

    Args:
        q: ``(N, 5)`` Q-values in ``Action`` order.
        positions: ``(N, 2)`` current cells.
        history: ``(N, 4, 2)`` positions, most recent (the current one) first.
        world: the map, goals and distance fields.
        tricks: which tricks run.

    Returns:
        ``(N,)`` actions in ``Action`` order.
    """
    flat = positions[:, 0] * world.width + positions[:, 1]
    actions = np.argmax(q, axis=1)
    if tricks.hybrid:
        actions = hybrid_guidance(actions, flat, world, tricks)
    if tricks.tie_break:
        actions = tie_break(actions, q.copy(), flat, world.neighbours)
    if tricks.escape:
        actions = escape(actions, q, flat, history, world, tricks)
        if tricks.tie_break:
            actions = tie_break(actions, q.copy(), flat, world.neighbours)
    return actions


def _goal_flat(world: EphWorld) -> IntArray:
    return np.asarray(world.goals[:, 0] * world.width + world.goals[:, 1], dtype=np.int64)


def _blockers(kind: str, flat: IntArray, goal_flat: IntArray) -> IntArray:
    """Cells other agents block a path through: all agents, the finished ones, or none."""
    if kind == "agents":
        return flat
    return flat[flat == goal_flat] if kind == "finished" else flat[:0]


def hybrid_guidance(actions: IntArray, flat: IntArray, world: EphWorld, tricks: EphTricks) -> IntArray:
    """A shortest-path step for each agent off its goal with no unfinished agent within ``active_radius``."""
    out = actions.copy()
    goal_flat = _goal_flat(world)
    rows, cols = np.divmod(flat, world.width)
    unfinished = flat != goal_flat
    near = (np.abs(rows[:, None] - rows[None, :]) <= tricks.active_radius) & (np.abs(cols[:, None] - cols[None, :]) <= tricks.active_radius)
    np.fill_diagonal(near, False)
    alone = unfinished & ~(near & unfinished[None, :]).any(axis=1)
    for i in np.nonzero(alone)[0]:
        blocked = set(_blockers(tricks.hybrid_astar, flat, goal_flat).tolist()) - {int(flat[i])}
        step = path_step(world.neighbours, int(flat[i]), int(goal_flat[i]), blocked)
        if step is not None:
            out[i] = step
    return out


def path_step(neighbours: IntArray, start: int, goal: int, blocked: set[int]) -> int | None:
    """The first action (``Action`` index) of a shortest path avoiding ``blocked``, or ``None`` if there is none.

    Args:
        neighbours: ``(cells, 5)`` neighbour table.
        start: flat start cell.
        goal: flat goal cell.
        blocked: flat cells no path may enter (the goal excepted).
    """
    if start == goal:
        return 0
    first: dict[int, int] = {start: 0}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        for action in range(1, 5):
            nxt = int(neighbours[cell, action])
            if nxt < 0 or nxt in first or (nxt in blocked and nxt != goal):
                continue
            first[nxt] = action if cell == start else first[cell]
            if nxt == goal:
                return first[nxt]
            queue.append(nxt)
    return None


def _next_cells(actions: IntArray, flat: IntArray, neighbours: IntArray) -> IntArray:
    nxt = neighbours[flat, actions]
    return np.where(nxt < 0, flat, nxt)


def tie_break(actions: IntArray, q: FloatArray, flat: IntArray, neighbours: IntArray) -> IntArray:
    """Value-based tie-breaking: blocked moves, swaps and shared cells are re-decided by Q-value.

    The loser of a conflict (the lower Q-value of its chosen action; every mover when the cell
    is held by an agent that stays) masks that action and takes its next best one; repeated
    until no conflict is left or 100 rounds have passed (the environment settles the rest).
    ``q`` is modified in place.
    """
    actions = actions.copy()
    blocked = neighbours[flat, actions] < 0
    while blocked.any():
        q[blocked, actions[blocked]] = -np.inf
        actions[blocked] = np.argmax(q[blocked], axis=1)
        blocked = neighbours[flat, actions] < 0
    for _ in range(100):
        losers = _conflict_losers(actions, q, flat, neighbours)
        if not losers.any():
            break
        q[losers, actions[losers]] = -np.inf
        actions[losers] = np.argmax(q[losers], axis=1)
        stuck = neighbours[flat, actions] < 0
        actions[stuck] = 0
    return actions


def _conflict_losers(actions: IntArray, q: FloatArray, flat: IntArray, neighbours: IntArray) -> np.ndarray:
    """``(N,)`` bool: agents that lose a swap or a shared-cell conflict this round."""
    n = len(actions)
    nxt = _next_cells(actions, flat, neighbours)
    moving = nxt != flat
    value = q[np.arange(n), actions]
    losers = np.zeros(n, dtype=bool)
    where = {int(c): i for i, c in enumerate(flat)}
    for i in np.nonzero(moving)[0]:
        j = where.get(int(nxt[i]))
        if j is not None and j != i and nxt[j] == flat[i] and moving[j]:
            losers[i if value[i] < value[j] or (value[i] == value[j] and i > j) else j] = True
    if losers.any():
        return losers
    cells, inverse, counts = np.unique(nxt, return_inverse=True, return_counts=True)
    for c in np.nonzero(counts > 1)[0]:
        group = np.nonzero(inverse == c)[0]
        if not moving[group].all():
            losers[group[moving[group]]] = True
        else:
            losers[group[group != group[np.argmax(value[group])]]] = True
    return losers


def escape(actions: IntArray, q: FloatArray, flat: IntArray, history: IntArray, world: EphWorld, tricks: EphTricks) -> IntArray:
    """The advanced escape policy: an oscillating agent plans around the next cells of higher-priority agents.

    An agent is oscillating when it is off its goal, its move does not reach the goal and its
    positions ``t, t-2`` and ``t-1, t-3`` agree. Priority: the best Q-value, highest first.
    Without a path it takes the best-valued free move (staying if none is free).
    """
    out = actions.copy()
    goal_flat = _goal_flat(world)
    nxt = _next_cells(out, flat, world.neighbours)
    active = (flat != goal_flat) & (nxt != goal_flat)
    oscillating = (history[:, 0] == history[:, 2]).all(axis=1) & (history[:, 1] == history[:, 3]).all(axis=1)
    oscillating &= (history[:, 3] >= 0).all(axis=1)
    order = np.argsort(-q.max(axis=1), kind="stable")
    claimed: set[int] = set()
    base = set(_blockers(tricks.escape_astar, flat, goal_flat).tolist())
    for i in order:
        if active[i] and oscillating[i]:
            blocked = (base | claimed) - {int(flat[i])}
            step = path_step(world.neighbours, int(flat[i]), int(goal_flat[i]), blocked)
            out[i] = step if step is not None else _best_free(q[i], world.neighbours[flat[i]], blocked)
            nxt[i] = _next_cells(out[i : i + 1], flat[i : i + 1], world.neighbours)[0]
        claimed.add(int(nxt[i]))
    return out


def _best_free(q_row: FloatArray, neighbours_row: IntArray, blocked: set[int]) -> int:
    """The best-valued action whose cell is free and not ``blocked``; stay when there is none."""
    free = [a for a in range(5) if neighbours_row[a] >= 0 and int(neighbours_row[a]) not in blocked]
    return max(free, key=lambda a: q_row[a]) if free else 0


EPH_OPTION_NAMES = ("tie_break", "hybrid", "active_radius", "hybrid_astar", "escape", "escape_astar", "full", "selective")


def eph_tricks_from_options(options: dict[str, Any]) -> EphTricks:
    """``full=1`` (every trick, EPH's published single-solver setting) or the :class:`EphTricks` fields by name."""
    unknown = sorted(set(options) - set(EPH_OPTION_NAMES))
    if unknown:
        raise PolicyError(f"unknown EPH options {unknown}; known: {', '.join(EPH_OPTION_NAMES)}")
    base = EPH_FULL if options.get("full") else EphTricks()
    fields: dict[str, Any] = {k: (bool(v) if k in ("tie_break", "hybrid", "escape") else v)
                              for k, v in options.items() if k not in ("full", "selective")}
    return replace(base, **fields)


def eph_tricks_options(tricks: EphTricks) -> dict[str, int | str]:
    """The spec options that give ``tricks`` (the inverse of :func:`eph_tricks_from_options`).

    Only tricks that are on are written, with their settings: ``{}`` for EPH*, ``{"tie_break": 1,
    "hybrid": 1, "active_radius": 3, "hybrid_astar": "agents"}`` for tie-breaking with hybrid guidance.
    """
    options: dict[str, int | str] = {}
    if tricks.tie_break:
        options["tie_break"] = 1
    if tricks.hybrid:
        options.update(hybrid=1, active_radius=tricks.active_radius, hybrid_astar=tricks.hybrid_astar)
    if tricks.escape:
        options.update(escape=1, escape_astar=tricks.escape_astar)
    return options
