"""Deadlock detection: the execution plan, the detection window, the detector protocol, the rule engine.

The detection window holds, for each candidate agent, its goal and its positions at
the plan's steps ``0..detection_window`` (the current cell and the cells after each
of the first ``detection_window`` actions), with an arrived flag per step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from llmdr.types import BoolArray, FloatArray, IntArray, Strategy

VIEW_RADIUS = 4  # the 9x9 square around an off-goal agent
GROUP_DISTANCE = 2
FAR_GOAL = 8


@dataclass(frozen=True)
class ExecutionPlan:
    """A roll-out of the base policy from a snapshot.

    Attributes:
        start_step: the environment step at which the plan starts.
        positions: ``(T + 1, num_agents, 2)`` cells at plan steps ``0..T``.
        actions: ``(T, num_agents)`` actions taken.
        at_goal: ``(T + 1, num_agents)`` arrival flags.
        goal_distance: ``(T + 1, num_agents)`` BFS distance to goal.
        policy_states: the policy's hidden state after each plan step ``0..T`` (for
            resuming part-way through the plan).
        probs: the policy's ``(num_agents, 5)`` probabilities at each plan step ``0..T-1``
            (a resolution starting at step 0 reuses the first).
    """

    start_step: int
    positions: IntArray
    actions: IntArray
    at_goal: BoolArray
    goal_distance: IntArray
    policy_states: tuple[Any, ...] = ()
    probs: tuple[FloatArray, ...] = ()

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])

    def suffix(self, step: int) -> ExecutionPlan:
        """The plan from its step ``step`` on (a plan starting ``step`` steps later)."""
        return ExecutionPlan(
            self.start_step + step,
            self.positions[step:],
            self.actions[step:],
            self.at_goal[step:],
            self.goal_distance[step:],
            self.policy_states[step:],
            self.probs[step:],
        )


@dataclass(frozen=True)
class DetectionWindow:
    """What a detector sees. ``K`` candidates, ``T = detection_window + 1`` steps.

    Attributes:
        start_step: environment step of the first entry.
        agent_ids: ``(K,)`` candidate agent ids, ascending.
        goals: ``(K, 2)`` goal cells.
        positions: ``(K, T, 2)`` cells.
        arrived: ``(K, T)`` on-goal flags.
        goal_distance: ``(K, T)`` BFS distance to goal.
    """

    start_step: int
    agent_ids: IntArray
    goals: IntArray
    positions: IntArray
    arrived: BoolArray
    goal_distance: IntArray

    @property
    def num_candidates(self) -> int:
        return int(self.agent_ids.shape[0])

    @property
    def length(self) -> int:
        """Number of actions covered (``T - 1``)."""
        return int(self.positions.shape[1]) - 1

    def subset(self, agent_ids: Sequence[int]) -> DetectionWindow:
        """The window restricted to some of its agents (kept in ascending order)."""
        keep = np.isin(self.agent_ids, np.asarray(agent_ids, dtype=np.int64))
        return DetectionWindow(
            self.start_step,
            self.agent_ids[keep],
            self.goals[keep],
            self.positions[keep],
            self.arrived[keep],
            self.goal_distance[keep],
        )


@dataclass(frozen=True)
class DeadlockGroup:
    """Agents deadlocked together and the strategy to resolve them."""

    agent_ids: tuple[int, ...]
    strategy: Strategy  # written as the paper's JSON key "solution"

    def to_json(self) -> dict[str, Any]:
        return {"agent_id": list(self.agent_ids), "solution": self.strategy.value}


@dataclass(frozen=True)
class Detection:
    """A detector's answer: the groups, who decided (``rules``, ``llm``, ...) and extra facts."""

    groups: tuple[DeadlockGroup, ...] = ()
    decided_by: str = "rules"
    info: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class DeadlockDetector(Protocol):
    """Turns a detection window into deadlock groups."""

    name: str

    def detect(self, window: DetectionWindow) -> Detection:
        """Groups of deadlocked agents with a strategy each (empty when there is no deadlock)."""
        ...


def stall_onset(plan: ExecutionPlan, detection_window: int) -> int | None:
    """The first plan step ``s >= 1`` at which an agent off its goal stops for good, or ``None``.

    An agent *stops* at ``s`` when it moved into its cell at step ``s`` and then stays in
    that cell, off its goal, for the next ``detection_window`` steps. A window starting
    at ``s`` would show it as not moving; stalls already under way at the plan's start
    do not count (the detector has just judged those).
    """
    pos = plan.positions
    t = plan.length
    if t <= detection_window:
        return None
    same = (pos[1:] == pos[:-1]).all(axis=2)  # (T, N): no move between steps k and k+1
    held = np.cumsum(np.vstack([np.zeros((1, same.shape[1]), dtype=np.int64), same]), axis=0)  # (T+1, N)
    for s in range(1, t - detection_window + 1):
        still = held[s + detection_window] - held[s] == detection_window
        arrived_move = ~same[s - 1]
        if (still & arrived_move & ~plan.at_goal[s + detection_window]).any():
            return s
    return None


def makespan_onset(plan: ExecutionPlan, detection_window: int) -> int | None:
    """The plan step ``s - 1`` before the first step ``s`` beyond the window (``s > detection_window``)
    at which the makespan the agents could still reach grows (beyond its value at the window's end),
    or ``None``.

    That makespan is ``max_i (step + distance_i)``: it grows when an agent that sets it loses a
    step (a wait or a detour). A window starting at ``s - 1`` shows the loss to the detector and
    the resolver (see ``pace`` in :mod:`llmdr.strategies`); losses inside the window it has seen.
    """
    reach = plan.goal_distance.max(axis=1) + np.arange(plan.length + 1)  # (T + 1,)
    grows = np.nonzero(reach[detection_window + 1 :] > reach[min(detection_window, plan.length)])[0]
    return int(grows[0]) + detection_window if grows.size else None


def candidate_agents(plan: ExecutionPlan) -> IntArray:
    """Agents off their goal at some plan step, plus every agent in the 9x9 square around one.

    The square is taken around the off-goal agent's current cell (plan step 0).
    """
    off = ~plan.at_goal.all(axis=0)
    if not off.any():
        return np.zeros(0, dtype=np.int64)
    pos = plan.positions[0]
    return np.nonzero(off | near_any(pos, pos[off], VIEW_RADIUS))[0].astype(np.int64)


def near_any(cells: IntArray, centres: IntArray, radius: int) -> BoolArray:
    """``(len(cells),)``: whether each ``(row, col)`` cell lies within Chebyshev ``radius`` of a centre.

    Pairwise for few cells; for many, one count grid of the centres and its summed-area table
    (work grows with the area the cells span, not with cells x centres).
    """
    lo = np.minimum(cells.min(axis=0), centres.min(axis=0))
    span = np.maximum(cells.max(axis=0), centres.max(axis=0)) - lo + 1
    if len(cells) * len(centres) <= int(span[0]) * int(span[1]):
        return np.asarray((np.abs(cells[:, None, :] - centres[None, :, :]).max(axis=2) <= radius).any(axis=1))
    counts = np.zeros((int(span[0]) + 2 * radius + 1, int(span[1]) + 2 * radius + 1), dtype=np.int64)
    np.add.at(counts, (centres[:, 0] - lo[0] + radius + 1, centres[:, 1] - lo[1] + radius + 1), 1)
    table = counts.cumsum(axis=0).cumsum(axis=1)
    r0, c0 = cells[:, 0] - lo[0] + 1, cells[:, 1] - lo[1] + 1  # the square's top-left, shifted by radius
    r1, c1 = r0 + 2 * radius, c0 + 2 * radius
    inside = table[r1, c1] - table[r0 - 1, c1] - table[r1, c0 - 1] + table[r0 - 1, c0 - 1]
    return np.asarray(inside > 0)


def build_window(plan: ExecutionPlan, goals: IntArray, detection_window: int) -> DetectionWindow:
    """The first ``detection_window`` steps of the plan for its candidate agents."""
    ids = candidate_agents(plan)
    t = min(detection_window, plan.length) + 1
    return DetectionWindow(
        plan.start_step,
        ids,
        goals[ids],
        plan.positions[:t, ids].transpose(1, 0, 2).copy(),
        plan.at_goal[:t, ids].T.copy(),
        plan.goal_distance[:t, ids].T.copy(),
    )


# -- the rule engine ----------------------------------------------------------------------
def revisits(path: IntArray) -> bool:
    """True when a ``(T, 2)`` path returns to a cell it had left."""
    cells = [tuple(p) for p in path.tolist()]
    seen: set[tuple[int, ...]] = set()
    for i, c in enumerate(cells):
        if c in seen and cells[i - 1] != c:
            return True
        seen.add(c)
    return False


def revisit_mask(positions: IntArray) -> BoolArray:
    """``(K,)``: :func:`revisits` of each of ``(K, T, 2)`` paths, in one vector pass."""
    same = (positions[:, :, None, :] == positions[:, None, :, :]).all(axis=3)  # (K, T, T): cell i == cell j
    seen = np.tril(same, k=-1).any(axis=2)  # (K, T): cell j was held at an earlier step
    moved_in = np.zeros(seen.shape, dtype=bool)
    moved_in[:, 1:] = (positions[:, 1:] != positions[:, :-1]).any(axis=2)
    return np.asarray((seen & moved_in).any(axis=1))


def deadlocked_mask(window: DetectionWindow) -> BoolArray:
    """``(K,)``: not arrived at the window's end and (no progress toward the goal or a revisit).

    No movement implies no progress; wandering is a revisit or no net progress.
    """
    not_arrived = ~window.arrived[:, -1]
    no_progress = window.goal_distance[:, -1] >= window.goal_distance[:, 0]
    return np.asarray(not_arrived & (no_progress | revisit_mask(window.positions)))


def component_labels(adjacent: BoolArray) -> IntArray:
    """``(D,)`` the smallest member of each node's connected component in a symmetric ``(D, D)`` adjacency
    with a true diagonal (minimum-label propagation: a few vector passes for the small groups of a window,
    where building a sparse graph costs more than the search)."""
    n = len(adjacent)
    labels = np.arange(n)
    while True:
        nxt = np.where(adjacent, labels[None, :], n).min(axis=1)
        nxt = nxt[nxt]  # pointer jumping: labels converge in about log(diameter) passes
        if np.array_equal(nxt, labels):
            return labels
        labels = nxt


def group_agents(window: DetectionWindow, deadlocked: BoolArray) -> list[list[int]]:
    """Deadlocked agents within Manhattan distance 2 of each other (at the window's end) form
    groups, joined by arrived agents within distance 2 of a member. Returns window indices.

    Groups come in the order of their lowest member; an arrived agent close to several groups
    joins the first.
    """
    pos = window.positions[:, -1]
    dl = np.nonzero(deadlocked)[0]
    if dl.size == 0:
        return []
    close = np.abs(pos[dl, None, :] - pos[None, dl, :]).sum(axis=2) <= GROUP_DISTANCE  # (D, D)
    labels = component_labels(close)
    first: dict[int, list[int]] = {}
    for i, lab in enumerate(labels.tolist()):
        first.setdefault(lab, []).append(int(dl[i]))
    groups = list(first.values())  # by lowest member: dl is ascending
    arrived = np.nonzero(window.arrived[:, -1])[0]
    if arrived.size:
        near = np.abs(pos[arrived, None, :] - pos[None, dl, :]).sum(axis=2) <= GROUP_DISTANCE  # (A, D)
        free = np.ones(arrived.size, dtype=bool)
        for members, lab in zip(groups, first.keys()):
            joins = free & near[:, labels == lab].any(axis=1)
            free &= ~joins
            members.extend(arrived[joins].tolist())
    return [sorted(m) for m in groups]


def choose_strategy(window: DetectionWindow, members: Sequence[int], deadlocked: BoolArray | None = None) -> Strategy:
    """``leader`` for an independently deadlocked agent (the only deadlocked member; arrived
    agents grouped with it do not count) or when any member's goal is more than 8
    (Manhattan) away; ``radiation`` otherwise."""
    stuck = [m for m in members if deadlocked is None or deadlocked[m]]
    if len(stuck) <= 1:
        return Strategy.LEADER
    idx = np.asarray(members)
    gap = np.abs(window.positions[idx, -1] - window.goals[idx]).sum(axis=1)
    return Strategy.LEADER if bool((gap > FAR_GOAL).any()) else Strategy.RADIATION


class RuleDetector:
    """The prompt's rules as code: the default detector, no network."""

    name = "rules"

    def detect(self, window: DetectionWindow) -> Detection:
        """See :func:`deadlocked_mask`, :func:`group_agents` and :func:`choose_strategy`."""
        if window.num_candidates == 0:
            return Detection((), self.name)
        stuck = deadlocked_mask(window)
        groups = [
            DeadlockGroup(tuple(int(window.agent_ids[i]) for i in members), choose_strategy(window, members, stuck))
            for members in group_agents(window, stuck)
        ]
        return Detection(tuple(groups), self.name)


class NoDetector:
    """Never reports a deadlock: LLMDR then executes the base policy's plan unchanged."""

    name = "none"

    def detect(self, window: DetectionWindow) -> Detection:
        return Detection((), self.name)
