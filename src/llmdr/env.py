"""The MAPF environment with DHC/DCC step semantics, and cheap snapshots for look-ahead.

Step rules (applied to all agents at once, vectorised):

1. a move into an obstacle or off the map becomes stay;
2. two agents that would swap cells both stay;
3. several agents moving into one cell: an agent already staying there keeps it,
   otherwise the lowest index moves; the others stay;
4. rules 2-3 repeat until no conflict is left (an agent moving into the cell of an
   agent that ends up staying also stays).

Agents remain on the map at their goals and may be moved off them. An episode
succeeds at the first step at which every agent is on its goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llmdr.distances import DistanceTable, neighbour_table
from llmdr.errors import SolutionError
from llmdr.grid import Grid
from llmdr.instance import Instance
from llmdr.types import IntArray


@dataclass(frozen=True)
class EnvSnapshot:
    """The environment's mutable state: positions ``(num_agents, 2)`` and the step counter."""

    positions: IntArray
    step: int


def resolve_conflicts(current: IntArray, proposed: IntArray, num_cells: int) -> IntArray:
    """Apply the swap and vertex rules to flat cell indices until no conflict is left.

    Args:
        current: ``(num_agents,)`` flat cells now.
        proposed: ``(num_agents,)`` flat cells wanted (already legal on the map).
        num_cells: ``height * width`` of the map.

    Returns:
        ``(num_agents,)`` flat cells after the step.
    """
    nxt = proposed.copy()
    n = len(current)
    idx = np.arange(n)
    slot = np.full(num_cells, -1, dtype=np.int64)
    slot[current] = idx
    occupant = slot[nxt]
    while True:
        j = occupant
        has = j >= 0
        swap = np.zeros(n, dtype=bool)
        swap[has] = (j[has] != idx[has]) & (nxt[j[has]] == current[has])
        staying = nxt == current
        order = np.lexsort((idx, ~staying, nxt))
        sorted_next = nxt[order]
        losers = order[1:][sorted_next[1:] == sorted_next[:-1]]
        revert = swap.copy()
        revert[losers] = True
        revert &= ~staying
        if not revert.any():
            return nxt
        nxt[revert] = current[revert]
        occupant[revert] = idx[revert]


class Env:
    """One running episode.

    Attributes:
        instance: the problem.
        grid: its map.
        goals: ``(num_agents, 2)`` goal cells.
        positions: ``(num_agents, 2)`` current cells (do not write; use :meth:`step`).
        step_count: steps taken so far.
        distances: BFS distance fields of the goals.
        neighbours: ``(height * width, 5)`` flat neighbour per action, -1 where blocked.
    """

    def __init__(self, instance: Instance, distances: DistanceTable | None = None) -> None:
        self.instance = instance
        self.grid: Grid = instance.grid
        self.goals: IntArray = instance.goals
        self.num_agents = instance.num_agents
        self.width = self.grid.width
        self.num_cells = self.grid.height * self.grid.width
        self.distances = distances or DistanceTable(self.grid, instance.goals)
        self.neighbours = neighbour_table(self.grid)
        self.goal_flat = self.goals[:, 0] * self.width + self.goals[:, 1]
        self.positions = np.array(instance.starts, dtype=np.int64)
        self.step_count = 0

    # -- state -------------------------------------------------------------------------
    @property
    def flat_positions(self) -> IntArray:
        """``(num_agents,)`` flat cell index of each agent."""
        return self.positions[:, 0] * self.width + self.positions[:, 1]

    def at_goal(self) -> np.ndarray:
        """``(num_agents,)`` bool, True where the agent stands on its goal."""
        return np.asarray(self.flat_positions == self.goal_flat)

    def done(self) -> bool:
        """True when every agent is on its goal."""
        return bool(self.at_goal().all())

    def snapshot(self) -> EnvSnapshot:
        """A copy of the mutable state (one small array copy)."""
        return EnvSnapshot(self.positions.copy(), self.step_count)

    def restore(self, snap: EnvSnapshot) -> None:
        """Return to a snapshot taken earlier."""
        self.positions = snap.positions.copy()
        self.step_count = snap.step

    # -- dynamics ----------------------------------------------------------------------
    def proposed_cells(self, actions: IntArray) -> IntArray:
        """``(num_agents,)`` flat target cells of ``actions``; illegal moves become stay."""
        cur = self.flat_positions
        nxt = self.neighbours[cur, np.asarray(actions, dtype=np.int64)]
        return np.where(nxt < 0, cur, nxt)

    def step(self, actions: IntArray) -> IntArray:
        """Apply one joint action ``(num_agents,)`` of ``Action`` values; returns the new positions."""
        cur = self.flat_positions
        final = resolve_conflicts(cur, self.proposed_cells(actions), self.num_cells)
        self._set_flat(final)
        return self.positions

    def move_to(self, next_flat: IntArray) -> IntArray:
        """Execute collision-free next cells ``(num_agents,)`` (e.g. from PIBT) through the step rules.

        Raises :class:`SolutionError` if the rules would change any of them, which means
        the caller produced a conflicting or illegal joint move.
        """
        cur = self.flat_positions
        next_flat = np.asarray(next_flat, dtype=np.int64)
        legal = (self.neighbours[cur] == next_flat[:, None]).any(axis=1)
        final = resolve_conflicts(cur, np.where(legal, next_flat, cur), self.num_cells)
        bad = np.nonzero(final != next_flat)[0]
        if bad.size:
            i = int(bad[0])
            raise SolutionError(
                f"step {self.step_count}: agent {i} cannot move to {divmod(int(next_flat[i]), self.width)}",
                agents=tuple(int(b) for b in bad),
                step=self.step_count,
            )
        self._set_flat(final)
        return self.positions

    def _set_flat(self, flat: IntArray) -> None:
        rows, cols = np.divmod(flat, self.width)
        self.positions = np.stack([rows, cols], axis=1).astype(np.int64)
        self.step_count += 1
