"""PIBT: one collision-free step with priority inheritance and backtracking (Algorithm 1).

:func:`pibt_step` is the single primitive: current cells, agent priorities and each
agent's candidate actions in order of preference in, collision-free next cells out.
It accepts moves fixed in advance. :class:`PibtSolver` is plain PIBT (dynamic
priorities, shortest-path preference), used as a baseline method.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from llmdr.errors import SolutionError
from llmdr.native import native
from llmdr.types import BoolArray, FloatArray, IntArray

if TYPE_CHECKING:
    from llmdr.env import Env


class PibtFailure(SolutionError):
    """A move fixed in advance cannot be made without a collision."""


PREPASS_AGENTS = 32  # from this team size on, uncontested agents are settled in one vector pass
_NO_PAIRS = np.zeros(0, dtype=np.int64)  # the compiled step's (agent, cell) pairs settled beforehand: none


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

    In the NumPy search, with :data:`PREPASS_AGENTS` agents or more, an agent whose first candidate
    cell no other agent lists (and no other agent stands on) gets it at once (:func:`uncontested`):
    PIBT would give it that cell whatever the order, so only the contested agents go through the
    search. The compiled search needs no such pass.
    """
    current = np.asarray(current, dtype=np.int64)
    options = neighbours[current[:, None], np.asarray(candidates, dtype=np.int64)]
    pinned = {int(k): int(c) for k, c in (fixed or {}).items()}
    order = np.argsort(-np.asarray(priorities), kind="stable")
    if compiled():  # the compiled search needs no prepass (it would settle the same agents on the same cells)
        return _compiled_step(neighbours.shape[0], current, options, pinned, order)
    settled = np.zeros(len(current), dtype=bool)
    if len(current) >= PREPASS_AGENTS:
        settled = uncontested(current, options, pinned, neighbours.shape[0])
        order = order[~settled[order]]
    search = _Search(current.tolist(), options.tolist(), pinned)
    search.settle(np.nonzero(settled)[0].tolist(), options[settled, 0].tolist())
    for k, cell in search.pinned.items():
        if search.nxt[k] == -1:
            search.plan(k)
        if search.nxt[k] != cell:
            raise PibtFailure(f"fixed move of agent {k} to cell {cell} collides", agents=(k,))
    for k in order.tolist():
        if search.nxt[k] == -1:
            search.plan(k)
    return np.array(search.nxt, dtype=np.int64)


def on_map_step(env: Env, prio: FloatArray, order: IntArray, fixed: Mapping[int, int]) -> IntArray:
    """:func:`pibt_step` over the agents still on the map (:attr:`Env.active`): an agent that
    has left it (POGEMA's rules) neither moves nor blocks a cell. ``(num_agents,)`` flat next cells."""
    cur = env.flat_positions
    on = env.active
    if on.all():
        return pibt_step(env.neighbours, cur, prio, order, fixed=fixed)
    ids = np.flatnonzero(on)
    local = {int(a): i for i, a in enumerate(ids.tolist())}
    nxt = cur.copy()
    nxt[ids] = pibt_step(env.neighbours, cur[ids], prio[ids], order[ids],
                         fixed={local[a]: c for a, c in fixed.items() if a in local})
    return nxt


def compiled() -> bool:
    """Whether :func:`pibt_step` runs the compiled search (``llmdr._lacam``, built by ``setup.py``;
    ``LLMDR_PIBT=python`` turns it off). Both give the same moves."""
    return native("LLMDR_PIBT") is not None


def _compiled_step(num_cells: int, current: IntArray, options: IntArray, pinned: dict[int, int], order: IntArray) -> IntArray:
    """:func:`pibt_step`'s search on the compiled code (the same algorithm as :class:`_Search`, every agent in
    ``order``: no agent settled beforehand)."""
    compiled_step = native("LLMDR_PIBT")
    assert compiled_step is not None
    pin = np.full(len(current), -1, dtype=np.int64)
    fixed_order = np.fromiter(pinned.keys(), dtype=np.int64, count=len(pinned))
    if pinned:
        pin[fixed_order] = np.fromiter(pinned.values(), dtype=np.int64, count=len(pinned))
    raw, failed = compiled_step.pibt_step(num_cells, current, np.ascontiguousarray(options), options.shape[1], pin,
                                      np.ascontiguousarray(order, dtype=np.int64), _NO_PAIRS, fixed_order)
    if failed >= 0:
        raise PibtFailure(f"fixed move of agent {failed} to cell {pinned[failed]} collides", agents=(failed,))
    return np.frombuffer(raw, dtype=np.int64).copy()


def uncontested(current: IntArray, options: IntArray, pinned: Mapping[int, int], num_cells: int) -> BoolArray:
    """``(num_agents,)``: the agents whose first candidate cell is theirs in any PIBT order.

    Such an agent's first cell is free now (or is its own cell) and appears in no other
    agent's candidate cells (a pinned agent's only cell is its fixed one); pinned agents
    are never settled here.

    Args:
        current: ``(num_agents,)`` flat cells now.
        options: ``(num_agents, k)`` candidate cells, preferred first, -1 where blocked.
        pinned: agent -> fixed next cell.
        num_cells: cells of the map.
    """
    listed = options.copy()
    if pinned:
        keys = np.fromiter(pinned.keys(), dtype=np.int64, count=len(pinned))
        listed[keys] = -1
        listed[keys, 0] = np.fromiter(pinned.values(), dtype=np.int64, count=len(pinned))
    count = np.bincount(listed[listed >= 0], minlength=num_cells)
    occupied = np.zeros(num_cells, dtype=bool)
    occupied[current] = True
    first = options[:, 0]
    safe = np.maximum(first, 0)
    ok = (first >= 0) & (count[safe] == 1) & ((first == current) | ~occupied[safe])
    if pinned:
        ok[keys] = False
    return np.asarray(ok)


class _Search:
    """PIBT-H (Algorithm 1) with an explicit stack: priority inheritance as deep as the
    chain of pushed agents, without Python recursion."""

    def __init__(self, cur: list[int], options: list[list[int]], fixed: Mapping[int, int]) -> None:
        self.cur, self.options = cur, options
        self.occ_now = dict(zip(cur, range(len(cur))))
        self.occ_next: dict[int, int] = {}
        self.nxt = [-1] * len(cur)
        self.pinned = dict(fixed)

    def settle(self, agents: list[int], cells: list[int]) -> None:
        """Give ``agents`` their ``cells`` before the search (see :func:`uncontested`)."""
        for k, v in zip(agents, cells):
            self.nxt[k] = v
            self.occ_next[v] = k

    def cells(self, k: int) -> list[int]:
        """Agent ``k``'s candidate next cells, preferred first (-1 where blocked)."""
        if k in self.pinned:
            return [self.pinned[k]]
        return self.options[k]

    def plan(self, root: int) -> None:
        """Give ``root``, and every agent it pushes, a next cell (its own cell when none is free).

        Each stack entry is an agent, its candidate cells and how many it has tried; an
        agent whose pushed neighbour found a cell keeps the cell it took (success goes up
        the whole chain), one whose neighbour failed tries its next candidate.
        """
        cur, nxt, occ_now, occ_next = self.cur, self.nxt, self.occ_now, self.occ_next
        stack: list[list] = [[root, self.cells(root), 0]]
        ok = False  # outcome of the agent just popped
        while stack:
            frame = stack[-1]
            k, options = frame[0], frame[1]
            if ok and frame[2] > 0:
                stack.pop()
                continue
            here, pushed, ok = cur[k], False, False
            while frame[2] < len(options) and not (ok or pushed):
                v = options[frame[2]]
                frame[2] += 1
                j = occ_now.get(v, -1)
                if v < 0 or v in occ_next or (j >= 0 and j != k and nxt[j] == here):  # taken, or a swap
                    continue
                nxt[k], occ_next[v] = v, k
                pushed = j >= 0 and j != k and nxt[j] == -1  # j must move out first: inherit k's priority
                ok = not pushed
            if pushed:
                stack.append([j, self.cells(j), 0])
                continue
            if not ok:  # no candidate left: k stays
                nxt[k], occ_next[here] = here, k
            stack.pop()


def order_by_distance(dist_after: IntArray, rng: np.random.Generator | None = None,
                      random_share: float = 1.0) -> IntArray:
    """``(num_agents, 5)`` actions sorted by distance-to-goal after the move; ties broken randomly.

    Args:
        dist_after: ``(num_agents, 5)`` distance after each action.
        rng: tie-break randomness; ``None`` breaks ties in ``Action`` order.
        random_share: with ``rng``, each agent's ties are random with this probability (drawn from ``rng``
            after the ties' noise), else in ``Action`` order.
    """
    in_order = np.arange(dist_after.shape[1]) * 1e-3
    if rng is None:
        noise = in_order
    else:
        noise = rng.random(dist_after.shape)
        if random_share < 1.0:
            noise[rng.random(len(dist_after)) >= random_share] = in_order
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
