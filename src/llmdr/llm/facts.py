"""The facts of a detection window that a model reads badly from a position table.

Used by the ``digest`` prompt: per agent, the cells visited, the moves made, whether it
revisited a cell, its BFS distance to goal at each step, its Manhattan gap to the goal at
the last step and the agents within Manhattan distance 2 at the last step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llmdr.detection import GROUP_DISTANCE, DetectionWindow, revisits
from llmdr.types import Coord


@dataclass(frozen=True)
class AgentFacts:
    """What one candidate agent did during the window (``T`` steps).

    Attributes:
        agent_id: the agent.
        goal: its goal cell.
        cells: its cell at each step, ``T`` entries.
        moves: steps at which it changed cell (``0..T-1``).
        revisited: it returned to a cell it had left.
        distances: its BFS distance to goal at each step, ``T`` entries.
        arrived: its on-goal flag at each step.
        goal_gap: Manhattan distance from its last cell to its goal.
        near: ``(agent_id, arrived at the last step)`` of each other agent within distance 2 at the last step.
    """

    agent_id: int
    goal: Coord
    cells: tuple[Coord, ...]
    moves: int
    revisited: bool
    distances: tuple[int, ...]
    arrived: tuple[bool, ...]
    goal_gap: int
    near: tuple[tuple[int, bool], ...]

    @property
    def progressed(self) -> bool:
        """Its distance to goal at the last step is smaller than at the first."""
        return self.distances[-1] < self.distances[0]

    @property
    def distinct_cells(self) -> int:
        return len(set(self.cells))


def window_facts(window: DetectionWindow) -> list[AgentFacts]:
    """One :class:`AgentFacts` per candidate agent, in window order."""
    last = window.positions[:, -1]  # (K, 2)
    gap_to = np.abs(last[:, None, :] - last[None, :, :]).sum(axis=2)  # (K, K) Manhattan
    out = []
    for i in range(window.num_candidates):
        path = window.positions[i]
        near = tuple(
            (int(window.agent_ids[j]), bool(window.arrived[j, -1]))
            for j in range(window.num_candidates)
            if j != i and gap_to[i, j] <= GROUP_DISTANCE
        )
        out.append(AgentFacts(
            agent_id=int(window.agent_ids[i]),
            goal=(int(window.goals[i, 0]), int(window.goals[i, 1])),
            cells=tuple((int(r), int(c)) for r, c in path.tolist()),
            moves=int((path[1:] != path[:-1]).any(axis=1).sum()),
            revisited=revisits(path),
            distances=tuple(int(d) for d in window.goal_distance[i]),
            arrived=tuple(bool(a) for a in window.arrived[i]),
            goal_gap=int(np.abs(path[-1] - window.goals[i]).sum()),
            near=near,
        ))
    return out
