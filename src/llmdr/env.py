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

:class:`PogemaEnv` has POGEMA's rules instead (agents leave the map on arrival, moves in
index order, :func:`priority_step`); :func:`make_env` picks one by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llmdr.distances import DistanceTable, distance_table, neighbour_table
from llmdr.errors import SolutionError
from llmdr.grid import Grid
from llmdr.instance import Instance
from llmdr.native import native
from llmdr.types import IntArray


@dataclass(frozen=True)
class EnvSnapshot:
    """The environment's mutable state: positions ``(num_agents, 2)`` and the step counter."""

    positions: IntArray
    step: int


def resolve_conflicts(current: IntArray, proposed: IntArray, num_cells: int,
                      scratch: npt.NDArray[np.int32] | None = None) -> IntArray:
    """Apply the swap and vertex rules to flat cell indices until no conflict is left.

    An agent moving into the cell of an agent moving into its own (a swap) stays; of the agents wanting
    one cell, an agent that stays wins, else the lowest index, and the others stay (which may start new
    conflicts). Compiled when built and ``scratch`` is given (``LLMDR_STEP=python``: the NumPy twin).

    Args:
        current: ``(num_agents,)`` flat cells now.
        proposed: ``(num_agents,)`` flat cells wanted (already legal on the map).
        num_cells: ``height * width`` of the map.
        scratch: ``(2 * num_cells,)`` int32, -1 everywhere (left so): the compiled rule's work space
            (:meth:`Env.settle` keeps one per environment).

    Returns:
        ``(num_agents,)`` flat cells after the step.
    """
    module = native("LLMDR_STEP")
    if module is not None and scratch is not None:
        out = np.empty(len(current), dtype=np.int64)
        module.resolve_conflicts(np.ascontiguousarray(current, dtype=np.int64), np.ascontiguousarray(proposed, dtype=np.int64),
                                 scratch, out)
        return out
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
        follow_lower_only: whether an agent may enter a cell another leaves in the same step only
            when that one has the lower index (POGEMA's priority rule); here any agent may follow.
    """

    follow_lower_only = False

    def __init__(self, instance: Instance, distances: DistanceTable | None = None) -> None:
        self.instance = instance
        self.grid: Grid = instance.grid
        self.goals: IntArray = instance.goals
        self.num_agents = instance.num_agents
        self.width = self.grid.width
        self.num_cells = self.grid.height * self.grid.width
        self.distances = distances if distances is not None else distance_table(self.grid, instance.goals)
        self.neighbours = neighbour_table(self.grid)
        self.goal_flat = self.goals[:, 0] * self.width + self.goals[:, 1]
        self.positions = np.array(instance.starts, dtype=np.int64)
        self.step_count = 0
        self._flat: tuple[IntArray, IntArray] | None = None  # (positions, their flat cells): flat_positions' cache
        self._scratch: npt.NDArray[np.int32] | None = None  # the compiled step rule's work space (see settle)

    # -- state -------------------------------------------------------------------------
    @property
    def flat_positions(self) -> IntArray:
        """``(num_agents,)`` flat cell index of each agent (read-only; computed once per ``positions`` array)."""
        cached = self._flat
        if cached is not None and cached[0] is self.positions:
            return cached[1]
        flat = self.positions[:, 0] * self.width + self.positions[:, 1]
        flat.setflags(write=False)
        self._flat = (self.positions, flat)
        return flat

    def settle(self, current: IntArray, proposed: IntArray) -> IntArray:
        """:func:`resolve_conflicts` on this map, with the environment's own work space."""
        if self._scratch is None:
            self._scratch = np.full(2 * self.num_cells, -1, dtype=np.int32)
        return resolve_conflicts(current, proposed, self.num_cells, self._scratch)

    def at_goal(self) -> np.ndarray:
        """``(num_agents,)`` bool, True where the agent stands on its goal."""
        return np.asarray(self.flat_positions == self.goal_flat)

    @property
    def active(self) -> npt.NDArray[np.bool_]:
        """``(num_agents,)`` True for agents still on the map: every agent under these rules (agents stay
        on their goals); :class:`PogemaEnv`'s arrived agents leave it."""
        return np.ones(self.num_agents, dtype=bool)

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
        final = self.settle(cur, self.proposed_cells(actions))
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
        final = self.settle(cur, np.where(legal, next_flat, cur))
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
        positions = np.empty((len(flat), 2), dtype=np.int64)
        np.divmod(np.asarray(flat, dtype=np.int64), self.width, out=(positions[:, 0], positions[:, 1]))
        self.positions = positions
        self.step_count += 1

    def cuts_plan(self, agents: IntArray, plan: IntArray) -> bool:
        """Whether these rules would cut short a collision-free ``plan`` (``(T + 1, len(agents))`` flat cells,
        ``plan[0]`` the agents' cells now) of ``agents`` while every other agent stands still: never here."""
        return False

    def schedule(self, agents: IntArray, plan: IntArray) -> IntArray | None:
        """``plan`` (``(T + 1, len(agents))`` flat cells, collision-free, ``plan[0]`` the agents' cells now) as these
        rules run it step by step while every other agent stands still, or ``None`` when they cannot: here the plan
        itself."""
        return plan


# -- POGEMA semantics ------------------------------------------------------------------------
PRIORITY_FREE = np.iinfo(np.int64).max  # a cell no agent of :func:`priority_step`'s pass has entered


def priority_step(current: IntArray, proposed: IntArray, active: npt.NDArray[np.bool_],
                  scratch: tuple[IntArray, IntArray] | None = None) -> IntArray:
    """POGEMA's ``collision_system="priority"``: agents move one by one in index order.

    Agent ``i`` (active) moves when its wanted cell is empty at its turn: not held by an active
    agent that moves after it (``j > i``, still on its old cell), nor taken by one that moved
    before it (``j < i``). Inactive agents (arrived, off the map) neither move nor block. The
    sequential rule is computed as the fixed point of one vectorised pass (agent ``i``'s outcome
    depends only on agents ``< i``, so at most ``num_agents`` passes; usually two or three).

    Args:
        current: ``(num_agents,)`` flat cells now.
        proposed: ``(num_agents,)`` flat cells wanted (already legal on the map).
        active: ``(num_agents,)`` True for agents still on the map.
        scratch: work space of two ``(num_cells,)`` int64 arrays, the first -1 everywhere, the second
            :data:`PRIORITY_FREE` everywhere, and left so (only the cells the agents touch are written, so a
            pass costs O(agents), not O(map)); ``None``: allocated for this call.

    Returns:
        ``(num_agents,)`` flat cells after the step.
    """
    if scratch is None:
        size = int(max(current.max(initial=0), proposed.max(initial=0))) + 1
        scratch = np.full(size, -1, dtype=np.int64), np.full(size, PRIORITY_FREE, dtype=np.int64)
    slot, first = scratch
    n = len(current)
    idx = np.arange(n)
    ids, held = idx[active], current[active]
    slot[held] = ids
    may = active & (proposed != current) & (slot[proposed] <= idx)  # not held by a later agent
    slot[held] = -1
    final = np.where(may, proposed, current)
    for _ in range(n + 1):
        cells = final[active]
        np.minimum.at(first, cells, ids)
        nxt = np.where(may & (first[proposed] >= idx), proposed, current)
        first[cells] = PRIORITY_FREE
        if np.array_equal(nxt, final):
            break
        final = nxt
    return final


class PogemaEnv(Env):
    """An episode under POGEMA's MAPF rules (``on_target="finish"``, ``collision_system="priority"``).

    An agent that stands on its goal after a step has arrived: it leaves the map (it neither
    moves nor blocks anyone; its recorded position stays its goal, so another agent may later
    be recorded on the same cell). Moves are settled by :func:`priority_step`. Whether an agent
    is still on the map follows from the state alone (``positions`` and ``step_count``), so
    :meth:`snapshot` / :meth:`restore` are :class:`Env`'s.
    """

    semantics = "pogema"
    follow_lower_only = True  # an agent enters a cell its occupant leaves only after it: a lower index
    changed_moves = 0  # joint-move entries :meth:`move_to` turned into stays, over the episode
    _priority: tuple[IntArray, IntArray] | None = None  # priority_step's work space (see _priority_scratch)

    @property
    def active(self) -> npt.NDArray[np.bool_]:
        """``(num_agents,)`` True for agents still on the map (all of them before the first step)."""
        return self._on_map(self.flat_positions, self.step_count)

    def _on_map(self, flat: IntArray, step: int) -> npt.NDArray[np.bool_]:
        """Which agents at flat cells ``flat`` after ``step`` steps are still on the map: all before the
        first step, afterwards those off their goals."""
        if step == 0:
            return np.ones(self.num_agents, dtype=bool)
        return np.asarray(flat != self.goal_flat)

    def _priority_scratch(self) -> tuple[IntArray, IntArray]:
        """:func:`priority_step`'s work space for this map (made on first use, shared by the episode's steps)."""
        if self._priority is None:
            self._priority = (np.full(self.num_cells, -1, dtype=np.int64),
                              np.full(self.num_cells, PRIORITY_FREE, dtype=np.int64))
        return self._priority

    def step(self, actions: IntArray) -> IntArray:
        """Apply one joint action ``(num_agents,)`` under :func:`priority_step`; returns the new positions."""
        cur = self.flat_positions
        self._set_flat(priority_step(cur, self.proposed_cells(actions), self.active, self._priority_scratch()))
        return self.positions

    def cuts_plan(self, agents: IntArray, plan: IntArray) -> bool:
        """Whether :func:`priority_step` would stop a move of ``plan`` (see :meth:`Env.cuts_plan`): an agent
        following a later-indexed one into the cell it leaves, or a rotation, which LaCAM's plans may hold;
        an agent that arrives leaves the map (its later moves are moot)."""
        cur = self.flat_positions.copy()
        agents = np.asarray(agents, dtype=np.int64)
        for t in range(1, len(plan)):
            proposed = cur.copy()
            proposed[agents] = plan[t]
            active = self._on_map(cur, self.step_count + t - 1)
            nxt = priority_step(cur, proposed, active, self._priority_scratch())
            if not np.array_equal(nxt[active], proposed[active]):
                return True
            cur = nxt
        return False

    def schedule(self, agents: IntArray, plan: IntArray) -> IntArray | None:
        """``plan`` (see :meth:`Env.schedule`) as POGEMA's priority rule can run it: each agent takes its own moves
        in order, and enters a cell only once every agent the plan has there before it has left it, so the plan's
        order at every cell is kept (an action dependency graph, Hoenig et al. 2019). A move the rule stops (the
        occupant leaves after the agent in index order) waits a step instead; an agent that arrives leaves the map,
        and its remaining moves with it. The other agents stand still.

        Returns:
            ``(T' + 1, len(agents))`` flat cells, each row one step of these rules (``T' >= T`` less the steps of
            agents that arrive early), or ``None`` when no agent can move (a rotation: agents round a cycle of
            cells, which the rule cannot run; :func:`llmdr.lacam.solve` with ``rotations=False`` plans none).
        """
        agents = np.asarray(agents, dtype=np.int64)
        moves = _plan_moves(plan)
        cur, step = self.flat_positions.copy(), self.step_count
        out = [cur[agents].copy()]
        left = {a: list(reversed(cells)) for a, cells in enumerate(moves.paths) if cells}  # next move last
        while True:
            active = self._on_map(cur, step)
            gone = ~active[agents]  # an agent off the map (arrived) takes none of its moves left
            for a in [a for a in left if gone[a] or not left[a]]:
                for cell in left.pop(a):
                    moves.queues[cell].remove(a)
            if not left:
                return np.stack(out)
            proposed = cur.copy()
            for a, cells in left.items():
                if moves.queues[cells[-1]][-1] == a:  # next in line for its cell
                    proposed[agents[a]] = cells[-1]
            nxt = priority_step(cur, proposed, active, self._priority_scratch())
            moved = np.flatnonzero(nxt[agents] != cur[agents]).tolist()
            if not moved:
                return None
            for a in moved:
                moves.queues[left[a].pop()].pop()
            cur, step = nxt, step + 1
            out.append(cur[agents].copy())

    def move_to(self, next_flat: IntArray) -> IntArray:
        """Execute a joint move ``(num_agents,)`` (e.g. from PIBT) as POGEMA would execute its actions.

        Unlike :meth:`Env.move_to` this never raises: under these rules a resolver's plan can be
        cut short by the environment itself, so the rules settle every joint move. The moves of
        agents that left the map are ignored, a cell that is not a neighbour is a stay (a planned
        move whose previous step was blocked), and a move POGEMA's priority rule blocks (entering
        a cell a later-indexed agent leaves in the same step) is a stay. The moves changed so are
        counted in ``changed_moves``.
        """
        cur, active = self.flat_positions, self.active
        wanted = np.asarray(next_flat, dtype=np.int64)
        legal = (self.neighbours[cur] == wanted[:, None]).any(axis=1) & active
        final = priority_step(cur, np.where(legal, wanted, cur), active, self._priority_scratch())
        self.changed_moves += int((final != wanted)[active].sum())
        self._set_flat(final)
        return self.positions


@dataclass
class PlanMoves:
    """A plan's moves: each agent's cells in the order it enters them, and each cell's agents in the order they
    enter it (both as stacks: the next one last)."""

    paths: list[list[int]]
    queues: dict[int, list[int]]


def _plan_moves(plan: IntArray) -> PlanMoves:
    """The moves of ``plan`` (``(T + 1, k)`` flat cells; a wait is no move)."""
    steps, agents = np.nonzero(plan[1:] != plan[:-1])  # row-major: by step, then agent
    cells = plan[1:][steps, agents].tolist()
    paths: list[list[int]] = [[] for _ in range(plan.shape[1])]
    queues: dict[int, list[int]] = {}
    for a, cell in zip(agents.tolist(), cells):
        paths[a].append(cell)
        queues.setdefault(cell, []).append(a)
    for q in queues.values():
        q.reverse()
    return PlanMoves(paths, queues)


def make_env(instance: Instance, semantics: str = "dhc", distances: DistanceTable | None = None) -> Env:
    """The environment of ``instance`` under ``semantics``.

    Args:
        instance: the problem.
        semantics: ``dhc`` (:class:`Env`, the paper's rules) or ``pogema`` (:class:`PogemaEnv`).
        distances: BFS distance fields to reuse.

    Returns:
        The environment; ``ValueError`` for an unknown ``semantics``.
    """
    kinds: dict[str, type[Env]] = {"dhc": Env, "pogema": PogemaEnv}
    if semantics not in kinds:
        raise ValueError(f"semantics must be one of {tuple(kinds)}, got {semantics!r}")
    return kinds[semantics](instance, distances)
