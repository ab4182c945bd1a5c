"""PIBT: one collision-free step with priority inheritance and backtracking (Algorithm 1).

:func:`pibt_step` is the single primitive: current cells, agent priorities and each
agent's candidate actions in order of preference in, collision-free next cells out.
It accepts moves fixed in advance. :class:`PibtSolver` is plain PIBT (dynamic
priorities, shortest-path preference), used as a baseline method.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping

import numpy as np

from llmdr.errors import SolutionError
from llmdr.types import FloatArray, IntArray


class PibtFailure(SolutionError):
    """A move fixed in advance cannot be made without a collision."""


def pibt_step(
    neighbours: IntArray,
    current: IntArray,
    priorities: FloatArray,
    candidates: IntArray,
    fixed: Mapping[int, int] | None = None,
) -> IntArray:
    """One PIBT step.

    Args:
        neighbours: ``(height * width, 5)`` flat neighbour per action, -1 where blocked
            (see :func:`llmdr.distances.neighbour_table`).
        current: ``(num_agents,)`` flat cells now.
        priorities: ``(num_agents,)``; higher plans first.
        candidates: ``(num_agents, k)`` actions per agent, preferred first (any ``k`` >= 1;
            an agent that can take none of them stays, or is pushed by inheritance).
        fixed: agent -> flat next cell, decided before everyone else (planned first, in
            the given order); raises :class:`PibtFailure` if one cannot be honoured.

    Returns:
        ``(num_agents,)`` flat next cells with no vertex and no swap conflict.
    """
    cur = current.tolist()
    nbr = neighbours
    cand = candidates.tolist()
    n = len(cur)
    occ_now = {c: i for i, c in enumerate(cur)}
    occ_next: dict[int, int] = {}
    nxt = [-1] * n

    def plan(k: int, options: list[int]) -> bool:
        here = cur[k]
        for v in options:
            if v < 0 or v in occ_next:
                continue
            j = occ_now.get(v, -1)
            if j >= 0 and j != k and nxt[j] == here:
                continue
            nxt[k] = v
            occ_next[v] = k
            if j >= 0 and j != k and nxt[j] == -1 and not plan(j, _cells(j)):
                continue
            return True
        nxt[k] = here
        occ_next[here] = k
        return False

    pinned = {int(k): int(c) for k, c in (fixed or {}).items()}

    def _cells(k: int) -> list[int]:
        if k in pinned:
            return [pinned[k]]
        row = nbr[cur[k]]
        return [int(row[a]) for a in cand[k]]

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 4 * n + 200))
    try:
        for k, cell in pinned.items():
            if nxt[k] == -1:
                plan(k, [cell])
            if nxt[k] != cell:
                raise PibtFailure(f"fixed move of agent {k} to cell {cell} collides", agents=(k,))
        for k in np.argsort(-np.asarray(priorities), kind="stable").tolist():
            if nxt[k] == -1:
                plan(k, _cells(k))
    finally:
        sys.setrecursionlimit(limit)
    return np.array(nxt, dtype=np.int64)


def order_by_distance(dist_after: IntArray, rng: np.random.Generator | None = None) -> IntArray:
    """``(num_agents, 5)`` actions sorted by distance-to-goal after the move; ties broken randomly.

    Args:
        dist_after: ``(num_agents, 5)`` distance after each action.
        rng: tie-break randomness; ``None`` breaks ties in ``Action`` order.
    """
    noise = rng.random(dist_after.shape) if rng is not None else np.arange(dist_after.shape[1]) * 1e-3
    return np.argsort(dist_after + noise * 0.5, axis=1, kind="stable").astype(np.int64)


class PibtPriorities:
    """PIBT's dynamic priorities: grow by one per step while off goal, reset on arrival.

    Ties are broken by a fixed random offset in ``[0, 1)`` per agent.
    """

    def __init__(self, num_agents: int, seed: int = 0) -> None:
        self.offset = np.random.default_rng(seed).random(num_agents)
        self.values = self.offset.copy()

    def update(self, at_goal: np.ndarray) -> FloatArray:
        """Advance one step given ``(num_agents,)`` arrival flags; returns the priorities."""
        self.values = np.where(at_goal, self.offset, self.values + 1.0)
        return self.values
