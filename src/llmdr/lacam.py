"""LaCAM: configuration-space search with lazy constraints, PIBT as the configuration generator.

LaCAM (Okumura, AAAI 2023) searches depth first over *configurations* (one cell per
agent). Each high-level node keeps a queue of low-level *constraints*: a constraint fixes
the next cell of the first ``k`` agents in the node's order, and PIBT
(:func:`llmdr.pibt.pibt_step`, its ``fixed`` argument) fills in everyone else. Children of
a constraint are generated lazily, one more agent fixed at a time, so the search is
complete: when every constraint of every node has been tried without reaching the goal
configuration, the instance has no solution. LaCAM* (Okumura, IJCAI 2023) keeps searching
after the first solution with ``g`` = depth (the makespan), rewiring known configurations
reached by a shorter path and pruning nodes that cannot beat the best plan.

Agents in different connected parts of the map never meet, so :func:`solve` splits them
into independent sub-problems first: a closed pocket whose agents cannot swap is found
unsolvable quickly, whatever the rest of the map holds.

With ``rotations=False`` (what :class:`~llmdr.env.PogemaEnv` needs) the search plans no rotation, agents moving
round a cycle of cells each into the cell the next one leaves (:func:`rotation_agents`): POGEMA's priority rule,
under which an agent enters a cell only after its occupant has left it in index order, cannot execute one, while
every other plan runs under that rule with waits put in where the order needs them
(:meth:`llmdr.env.PogemaEnv.schedule`). On a cycle PIBT made, one agent with a free neighbour cell moves there
instead (the cycle becomes a chain), else the cycle's agents stay; a configuration whose constraint moves an
agent round one is left out, so the search stays complete over the configurations reached without a rotation.
Among cells as near its goal, PIBT then tries one that a higher-indexed agent holds last (under the rule,
following that agent is a wait).

Two implementations of the same search: a compiled one (``llmdr._lacam``, C, built by
``setup.py`` when a compiler is present; about a hundred times more nodes per second, with
LaCAM2's swap inside PIBT and its rare random restart) and this module's pure-Python one
(``_Search``, used when the extension is missing or ``LLMDR_LACAM=python``). Both return
plans that :mod:`llmdr.validator` accepts; their tie breaks differ, so the plans can too.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt

from llmdr.distances import UNREACHABLE, action_cells
from llmdr.errors import InstanceError
from llmdr.native import native
from llmdr.pibt import PibtFailure, order_by_distance, pibt_step
from llmdr.types import FloatArray, IntArray

if TYPE_CHECKING:
    from llmdr.env import Env

STATUSES = ("solved", "unsolvable", "timeout")
MEMORY_LIMIT = 1 << 30
"""Bytes of configurations the compiled search may hold before it gives up (reported as a timeout)."""
Distances = FloatArray | IntArray | npt.NDArray[np.int32]  # (n, num_cells) distance to each agent's goal

Constraint = tuple["Constraint | None", int, int, int]  # (parent, agent, cell, depth); depth = agents fixed


@dataclass(frozen=True)
class LacamResult:
    """The outcome of :func:`solve`.

    Attributes:
        status: ``solved``, ``unsolvable`` (the search space is exhausted) or ``timeout``
            (the time or node budget ran out first).
        plan: ``(T + 1, num_agents)`` flat cells per step, ``plan[0]`` the starts and
            ``plan[-1]`` the goals; ``None`` unless solved.
        nodes: high-level nodes generated.
        seconds: wall time of the call.
        refined: whether the anytime phase shortened the first solution.
        implementation: ``compiled`` (``llmdr._lacam``) or ``python`` (the fallback search).
    """

    status: str
    plan: IntArray | None
    nodes: int
    seconds: float
    refined: bool = False
    implementation: str = "python"

    @property
    def makespan(self) -> int | None:
        """``T``, the plan's steps (``None`` unless solved)."""
        return None if self.plan is None else len(self.plan) - 1


class _Node:
    """A high-level node: a configuration, its search tree of constraints, its best known parent."""

    __slots__ = ("config", "parent", "g", "h", "priorities", "order", "cand", "tree", "succ")

    def __init__(self, config: IntArray, parent: _Node | None, g: int, h: int, priorities: FloatArray,
                 cand: IntArray) -> None:
        self.config = config  # (n,) flat cells
        self.parent = parent
        self.g, self.h = g, h
        self.priorities = priorities  # (n,) PIBT priorities at this configuration
        self.order: list[int] = np.argsort(-priorities, kind="stable").tolist()
        self.cand = cand  # (n, 5) actions, preferred first
        self.tree: deque[Constraint | None] = deque([None])
        self.succ: list[_Node] = []


class _Swap:
    """The swap technique of LaCAM2, expressed as candidate orders for :func:`pibt_step`.

    In a corridor PIBT cannot let two agents pass each other: the one pushed keeps
    retreating ahead of the other. When agent ``i``'s preferred cell holds agent ``j``,
    ``j`` must get past ``i`` to reach its goal (no side branch on the way), and there
    is a branch behind ``i``, ``i`` reverses its preferences and ``j`` prefers ``i``'s
    cell: ``i`` backs up to the branch, pulling ``j`` along, and they pass there.

    Args:
        neighbours: ``(num_cells, 5)`` flat neighbour table (moves into blocked cells removed).
        goals: ``(n,)`` flat goals; dist: ``(n, num_cells)`` distances to them.
    """

    def __init__(self, neighbours: IntArray, goals: IntArray, dist: Distances) -> None:
        self.nbr, self.goals, self.dist = neighbours, goals.tolist(), dist
        self._adj: dict[int, list[int]] = {}
        self.occ: dict[int, int] = {}

    def adj(self, v: int) -> list[int]:
        """Cells next to ``v`` (read once per cell)."""
        out = self._adj.get(v)
        if out is None:
            out = self._adj[v] = [int(u) for u in self.nbr[v, 1:] if u >= 0]
        return out

    def reorder(self, config: IntArray, cand: IntArray, order: list[int]) -> None:
        """Reverse, in place, the candidates of each agent that must back up for a swap (``order``: priority first)."""
        cfg = config.tolist()
        self.occ = dict(zip(cfg, range(len(cfg))))
        involved: set[int] = set()
        for i in order:
            best = int(self.nbr[cfg[i], cand[i, 0]])
            j = self.occ.get(best, -1)
            if i in involved or j < 0 or j == i or j in involved:
                continue
            if self._required(i, j, cfg[i], cfg[j]) and self._possible(cfg[j], cfg[i]):
                cand[i] = cand[i, ::-1].copy()
                pull = int(np.nonzero(self.nbr[cfg[j]] == cfg[i])[0][0])  # j follows i into its cell
                cand[j] = [pull, *(a for a in cand[j].tolist() if a != pull)]
                involved.update((i, j))

    def _ahead(self, v_pusher: int, v_puller: int) -> tuple[int, int]:
        """Ways on from ``v_puller`` other than back to ``v_pusher`` (goal-parked dead ends excluded): count, one of them."""
        count, last = 0, -1
        for u in self.adj(v_puller):
            k = self.occ.get(u, -1)
            if u == v_pusher or (k >= 0 and self.goals[k] == u and len(self.adj(u)) == 1):
                continue
            count, last = count + 1, u
        return count, last

    def _required(self, pusher: int, puller: int, v_pusher: int, v_puller: int) -> bool:
        """Whether ``pusher`` advancing would only drive ``puller`` ahead of it down a branchless corridor."""
        dp, dq = self.dist[pusher], self.dist[puller]
        while dp[v_puller] < dp[v_pusher]:
            count, ahead = self._ahead(v_pusher, v_puller)
            if count >= 2:
                return False  # the puller can step aside
            if count == 0:
                break
            v_pusher, v_puller = v_puller, ahead
        return bool(dq[v_pusher] < dq[v_puller] and (dp[v_pusher] == 0 or dp[v_puller] < dp[v_pusher]))

    def _possible(self, v_pusher_origin: int, v_puller_origin: int) -> bool:
        """Whether backing up from ``v_puller_origin`` (away from ``v_pusher_origin``) reaches a branch."""
        v_pusher, v_puller = v_pusher_origin, v_puller_origin
        while v_puller != v_pusher_origin:
            count, ahead = self._ahead(v_pusher, v_puller)
            if count >= 2:
                return True
            if count == 0:
                return False
            v_pusher, v_puller = v_puller, ahead
        return False


class _Search:
    """LaCAM over one group of agents that share a connected part of the map.

    Args:
        neighbours: ``(num_cells, 5)`` flat neighbour per action, -1 where blocked.
        starts, goals: ``(n,)`` flat cells.
        dist: ``(n, num_cells)`` distance to each agent's goal.
        seed: seed of the tie breaks.
    """

    def __init__(self, neighbours: IntArray, starts: IntArray, goals: IntArray, dist: Distances,
                 seed: int, swap: bool = True, rotations: bool = True) -> None:
        self.nbr, self.goals, self.dist, self.rotations = neighbours, goals, dist, rotations
        self.swap = _Swap(neighbours, goals, dist) if swap else None
        self.agents = np.arange(len(starts))
        self.goal_key = goals.tobytes()
        self.rng = np.random.default_rng(seed)
        self.nodes = 0
        first = dist[self.agents, starts].astype(np.float64)
        offsets = first / (float(first.max(initial=0.0)) + 1.0) + self.rng.random(len(starts)) * 1e-3
        self.root = self._node(starts.copy(), None, offsets)
        self.explored: dict[bytes, _Node] = {starts.tobytes(): self.root}
        self.open: list[_Node] = [self.root]
        self.goal: _Node | None = self.root if self.root.config.tobytes() == self.goal_key else None

    def _node(self, config: IntArray, parent: _Node | None, priorities: FloatArray) -> _Node:
        self.nodes += 1
        nxt = action_cells(self.nbr, config)  # (n, 5)
        after = self.dist[self.agents[:, None], nxt]
        h = int(self.dist[self.agents, config].max(initial=0))
        g = 0 if parent is None else parent.g + 1
        if not self.rotations:  # POGEMA's rule: among cells as near the goal, one a higher index holds comes last
            after = after + 0.5 * (holders(config, nxt) > self.agents[:, None])
        cand = order_by_distance(cast(IntArray, after), self.rng)
        node = _Node(config, parent, g, h, priorities, cand)
        if self.swap is not None:
            self.swap.reorder(config, cand, node.order)
        return node

    def _child(self, parent: _Node, config: IntArray) -> _Node:
        """A new node reached from ``parent``: PIBT priorities grow off goal, drop to their fraction on it."""
        p = parent.priorities
        priorities = np.where(config == self.goals, p - np.floor(p), p + 1.0)
        return self._node(config, parent, priorities)

    def _expand(self, node: _Node, c: Constraint | None) -> None:
        """Queue the children of constraint ``c``: the next agent in order, fixed to each of its cells."""
        depth = 0 if c is None else c[3]
        if depth >= len(node.order):
            return
        i = node.order[depth]
        row = self.nbr[node.config[i]]
        for a in node.cand[i].tolist():
            if row[a] >= 0:
                node.tree.append((c, i, int(row[a]), depth + 1))

    def _successor(self, node: _Node, c: Constraint | None) -> IntArray | None:
        """The configuration PIBT makes under constraint ``c``; ``None`` when it cannot honour it."""
        fixed: dict[int, int] = {}
        chain = []
        while c is not None:
            chain.append((c[1], c[2]))
            c = c[0]
        for agent, cell in reversed(chain):
            fixed[agent] = cell
        try:
            config = pibt_step(self.nbr, node.config, node.priorities, node.cand, fixed=fixed or None)
        except PibtFailure:
            return None
        return config if self.rotations else self._break_rotations(node.config, config, fixed)

    def _break_rotations(self, current: IntArray, config: IntArray, fixed: dict[int, int]) -> IntArray | None:
        """``config`` with no rotation: on each cycle the first agent (from its lowest id on) that the constraint
        leaves free and that has a free neighbour cell moves there instead, nearest its goal (ties: action order),
        so the cycle becomes a chain; with none, the cycle's agents stay (no one else enters their cells: each is the
        next cell of one of them), or ``None`` when the constraint fixes one of them."""
        on_cycle = rotation_agents(current, config)
        if not on_cycle.size:
            return config
        holder = {c: i for i, c in enumerate(current.tolist())}
        taken = set(config.tolist())
        left = set(on_cycle.tolist())
        while left:
            start = min(left)
            cycle = [start]
            while (nxt := holder[int(config[cycle[-1]])]) != start:
                cycle.append(nxt)
            left -= set(cycle)
            if self._open(current, config, cycle, fixed, holder, taken):
                continue
            if any(a in fixed for a in cycle):
                return None
            config[cycle] = current[cycle]
        return config

    def _open(self, current: IntArray, config: IntArray, cycle: list[int], fixed: dict[int, int],
              holder: dict[int, int], taken: set[int]) -> bool:
        """Move the first free-to-move agent of ``cycle`` with a free neighbour cell there; whether one was."""
        for a in cycle:
            if a in fixed:
                continue
            free = [int(u) for u in self.nbr[current[a], 1:] if u >= 0 and int(u) not in holder and int(u) not in taken]
            if free:
                best = min(free, key=lambda u: self.dist[a, u])  # min keeps the first of equals: action order
                taken.discard(int(config[a]))
                config[a] = best
                taken.add(best)
                return True
        return False

    def step(self) -> None:
        """One iteration: try the next constraint of the node on top of OPEN."""
        node = self.open[-1]
        if self.goal is not None and node.g + node.h >= self.goal.g:
            self.open.pop()  # cannot lead to a shorter plan
            return
        if not node.tree:
            self.open.pop()
            return
        c = node.tree.popleft()
        self._expand(node, c)
        config = self._successor(node, c)
        if config is None:
            return
        known = self.explored.get(config.tobytes())
        if known is not None:
            node.succ.append(known)
            self.open.append(known)  # LaCAM*: revisit it, it may lead elsewhere now
            self._rewire(node)
            return
        child = self._child(node, config)
        node.succ.append(child)
        self.explored[config.tobytes()] = child
        self.open.append(child)
        if self.goal is None and config.tobytes() == self.goal_key:
            self.goal = child

    def _rewire(self, start: _Node) -> None:
        """Propagate a shorter depth from ``start`` along known edges (each edge costs one step)."""
        stack = [start]
        while stack:
            u = stack.pop()
            for v in u.succ:
                if u.g + 1 < v.g:
                    v.g, v.parent = u.g + 1, u
                    stack.append(v)

    def run(self, deadline: float, node_limit: int | None, floor: int = -1) -> str:
        """Search until the goal is found (or, once found, until no node can shorten it below ``floor``).

        Returns:
            ``solved``, ``unsolvable`` (OPEN empty, no goal) or ``timeout``.
        """
        refining = self.goal is not None
        while self.open:
            if refining and self.goal is not None and self.goal.g <= floor:
                return "solved"
            if not refining and self.goal is not None:
                return "solved"
            if time.perf_counter() > deadline or (node_limit is not None and self.nodes >= node_limit):
                return "solved" if self.goal is not None else "timeout"
            self.step()
        return "solved" if self.goal is not None else "unsolvable"

    def plan(self) -> IntArray:
        """``(T + 1, n)`` configurations from the root to the goal along the best parents."""
        assert self.goal is not None
        out: list[IntArray] = []
        node: _Node | None = self.goal
        while node is not None:
            out.append(node.config)
            node = node.parent
        return np.stack(out[::-1]) if out else np.zeros((1, 0), dtype=np.int64)


def solve(neighbours: IntArray, starts: IntArray, goals: IntArray, dist: Distances,
          time_limit: float = 1.0, node_limit: int | None = None, seed: int = 0,
          refine: float = 0.0, blocked: IntArray | None = None, rotations: bool = True) -> LacamResult:
    """Plan collision-free paths for every agent with LaCAM (LaCAM* refinement optional).

    Args:
        neighbours: ``(num_cells, 5)`` flat neighbour per ``Action``, -1 where blocked
            (``env.neighbours``).
        starts, goals: ``(n,)`` flat cells.
        dist: ``(n, num_cells)`` distance of each cell to agent ``i``'s goal (``UNREACHABLE``
            or ``inf`` where unreachable), e.g. ``env.distances.rows()``.
        time_limit: seconds for the first solution.
        node_limit: most high-level nodes to generate (``None``: no limit).
        seed: seed of the random tie breaks.
        refine: extra seconds of LaCAM* refinement of the makespan after the first solution
            (0: the first solution only).
        blocked: optional ``(num_cells,)`` bool, cells no agent may enter (agents outside the
            problem held in place).
        rotations: ``False``: no configuration reached by a rotation (see the module docstring).

    Returns:
        The :class:`LacamResult`; ``plan[0] == starts`` and ``plan[-1] == goals`` when solved.

    Raises:
        InstanceError: shapes disagree, or a start or goal is on a blocked cell.
    """
    t0 = time.perf_counter()
    starts, goals = np.asarray(starts, dtype=np.int64), np.asarray(goals, dtype=np.int64)
    nbr = np.asarray(neighbours, dtype=np.int64)
    if blocked is not None:  # the open cells as a problem of their own: the search's work is theirs, not the map's
        cells, sub = _compact(nbr, starts, goals, dist, blocked)
        left = max(0.0, time_limit - (time.perf_counter() - t0))
        found = solve(sub[0], sub[1], sub[2], sub[3], left, node_limit, seed, refine, rotations=rotations)
        plan = None if found.plan is None else cells[found.plan]
        return replace(found, plan=plan, seconds=time.perf_counter() - t0)
    _check_shapes(nbr, starts, goals, dist)
    if len(starts) == 0:
        return LacamResult("solved", np.zeros((1, 0), dtype=np.int64), 0, time.perf_counter() - t0)
    if (dist[np.arange(len(starts)), starts] >= UNREACHABLE).any():
        return LacamResult("unsolvable", None, 0, time.perf_counter() - t0)
    groups = _groups(starts, dist)
    if compiled():
        return _solve_compiled(nbr, starts, goals, dist, groups, seed, t0, time_limit, node_limit, refine, rotations)
    status, searches, nodes = _first_solutions(nbr, starts, goals, dist, groups, seed, t0 + time_limit, node_limit,
                                               rotations)
    if status != "solved":
        return LacamResult(status, None, nodes + sum(s.nodes for s in searches), time.perf_counter() - t0)
    first = max(len(s.plan()) for s in searches)
    if refine > 0:
        _refine(searches, time.perf_counter() + refine, node_limit)
    plan = _combine([s.plan() for s in searches], groups, len(starts))
    nodes += sum(s.nodes for s in searches)
    return LacamResult("solved", plan, nodes, time.perf_counter() - t0, len(plan) < first)


def runnable(env: Env, agents: IntArray, found: LacamResult) -> LacamResult:
    """``found`` (a plan of ``agents`` from ``env``'s current state) with its plan as ``env``'s rules run it, the other
    agents standing still (:meth:`~llmdr.env.Env.schedule`: the plan itself under the paper's rules, with waits put
    in under POGEMA's); status ``cut`` and no plan when those rules cannot run it (a rotation)."""
    if found.plan is None:
        return found
    plan = env.schedule(np.asarray(agents, dtype=np.int64), found.plan)
    if plan is found.plan:
        return found
    return replace(found, plan=plan) if plan is not None else replace(found, status="cut", plan=None)


def compiled() -> bool:
    """Whether :func:`solve` runs the compiled search (built, and not turned off by ``LLMDR_LACAM=python``)."""
    return native("LLMDR_LACAM") is not None


def _solve_compiled(nbr: IntArray, starts: IntArray, goals: IntArray, dist: Distances, groups: list[IntArray],
                    seed: int, t0: float, time_limit: float, node_limit: int | None, refine: float,
                    rotations: bool = True) -> LacamResult:
    """:func:`solve` on the compiled search, one call per group (unsolvable wins over timeout)."""
    compiled_search = native("LLMDR_LACAM")
    assert compiled_search is not None
    table = np.ascontiguousarray(nbr, dtype=np.int64)
    whole = _int32(dist)
    plans: list[IntArray] = []
    status, nodes, refined = "solved", 0, False
    for k, g in enumerate(groups):
        left_t = max(0.0, t0 + time_limit - time.perf_counter())
        left_n = -1 if node_limit is None else max(0, node_limit - nodes)
        rows = whole if len(g) == len(starts) else np.ascontiguousarray(whole[g])
        code, raw, used, better = compiled_search.search(
            table, np.ascontiguousarray(starts[g]), np.ascontiguousarray(goals[g]), rows, seed + k, left_n, left_t,
            refine / len(groups), 1, MEMORY_LIMIT, rotations)
        nodes += used
        if code == 1:
            return LacamResult("unsolvable", None, nodes, time.perf_counter() - t0, implementation="compiled")
        if code == 2:
            status = "timeout"
            continue
        assert raw is not None  # solved: the plan is there
        plans.append(np.frombuffer(raw, dtype=np.int64).reshape(-1, len(g)).copy())
        refined = refined or bool(better)
    if status != "solved":
        return LacamResult(status, None, nodes, time.perf_counter() - t0, implementation="compiled")
    return LacamResult("solved", _combine(plans, groups, len(starts)), nodes, time.perf_counter() - t0, refined,
                       "compiled")


def holders(config: IntArray, cells: IntArray) -> IntArray:
    """The agent on each of ``cells`` (any shape) in ``config`` (``(n,)`` distinct flat cells), -1 where none: a
    sorted search, no array of the map's size."""
    order = np.argsort(config, kind="stable")
    sorted_cells = config[order]
    at = np.minimum(np.searchsorted(sorted_cells, cells), len(config) - 1)
    return np.where(sorted_cells[at] == cells, order[at], -1)


def rotation_agents(current: IntArray, nxt: IntArray) -> IntArray:
    """The agents that the joint move from ``current`` to ``nxt`` (``(n,)`` flat cells, collision-free) takes round
    a cycle of cells, each into the cell the next one leaves (ascending; empty when there is no rotation).

    Each moving agent's successor is the agent on the cell it enters; cells and targets are distinct, so the
    successors form disjoint chains (ending at a free cell) and cycles, and an agent is on a cycle exactly when
    following its successor ``n`` times never reaches a free cell (pointer doubling: ``log2(n)`` vector steps).
    """
    n = len(current)
    moved = nxt != current
    if not moved.any():
        return np.zeros(0, dtype=np.int64)
    jump = np.append(np.where(moved, holders(current, nxt), -1), -1)  # jump[n] = -1: a free cell stays free
    for _ in range(max(1, n.bit_length())):
        jump = jump[jump]
    return np.flatnonzero(jump[:n] >= 0)


def _int32(dist: Distances) -> npt.NDArray[np.int32]:
    """``dist`` as a C-contiguous int32 array, ``UNREACHABLE`` where it is unreachable (or ``inf``)."""
    if dist.dtype == np.int32:
        return np.ascontiguousarray(dist)
    arr = np.asarray(dist)
    bad = ~np.isfinite(arr) | (arr >= UNREACHABLE) if arr.dtype.kind == "f" else arr >= UNREACHABLE
    return np.ascontiguousarray(np.where(bad, UNREACHABLE, arr).astype(np.int32))


def _check_shapes(neighbours: IntArray, starts: IntArray, goals: IntArray, dist: Distances) -> None:
    """Raise :class:`InstanceError` unless the shapes agree: ``(n,)``, ``(n,)``, ``(n, cells)``, ``(cells, 5)``."""
    n, num_cells = len(starts), len(neighbours)
    if goals.shape != (n,) or starts.ndim != 1 or dist.shape != (n, num_cells) or neighbours.shape[1:] != (5,):
        raise InstanceError(f"lacam: starts {starts.shape}, goals {goals.shape}, dist {dist.shape} and "
                            f"neighbours {neighbours.shape} disagree (want (n,), (n,), (n, cells), (cells, 5))")


def _compact(neighbours: IntArray, starts: IntArray, goals: IntArray, dist: Distances, blocked: IntArray,
             ) -> tuple[IntArray, tuple[IntArray, IntArray, IntArray, Distances]]:
    """The problem on the cells not ``blocked`` alone, renumbered in their order: ``(cells, (neighbours, starts,
    goals, dist))``, ``cells[i]`` the flat cell of local cell ``i``; moves into blocked cells are gone. The same
    search in the same order as on the whole map with those moves removed."""
    _check_shapes(neighbours, starts, goals, dist)
    mask = np.asarray(blocked, dtype=bool).reshape(-1)
    if mask.shape != (len(neighbours),):
        raise InstanceError(f"lacam: blocked has {mask.size} cells, the map {len(neighbours)}")
    bad = np.nonzero(mask[starts] | mask[goals])[0]
    if bad.size:
        raise InstanceError(f"lacam: agent {int(bad[0])} starts or ends on a blocked cell")
    cells = np.flatnonzero(~mask).astype(np.int64)
    local = np.full(len(neighbours) + 1, -1, dtype=np.int64)  # local[-1] (a blocked move's -1) stays -1
    local[cells] = np.arange(len(cells))
    sub = local[neighbours[cells]]
    sub_dist: Distances = dist[:, cells]
    return cells, (sub, local[starts], local[goals], sub_dist)


def _groups(starts: IntArray, dist: Distances) -> list[IntArray]:
    """Agents split by the connected part of the map they stand in (smallest group first).

    Agent ``j`` shares ``i``'s part when ``j``'s start can reach ``i``'s goal.
    """
    n = len(starts)
    reach = dist[:, starts] < UNREACHABLE  # (n, n): start of j reaches goal of i
    label = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if label[i] < 0:
            label[reach[i] | (np.arange(n) == i)] = i
    groups = [np.nonzero(label == k)[0] for k in np.unique(label)]
    return sorted(groups, key=len)


RESTART_NODES = 400
"""High-level nodes of a group's first attempt; each restart (a new seed) doubles it."""


def _first_solutions(nbr: IntArray, starts: IntArray, goals: IntArray, dist: Distances, groups: list[IntArray],
                     seed: int, deadline: float, node_limit: int | None,
                     rotations: bool = True) -> tuple[str, list[_Search], int]:
    """Every group's search run to its first solution; the first failure decides (unsolvable wins).

    Returns:
        The status, the groups' successful searches, and the nodes of the attempts given up.
    """
    searches: list[_Search] = []
    spent, status = 0, "solved"
    for g in groups:
        left = None if node_limit is None else max(0, node_limit - spent - sum(x.nodes for x in searches))
        found, search, wasted = _restarts(nbr, starts[g], goals[g], dist[g], seed, deadline, left, rotations)
        spent += wasted
        if found == "unsolvable":
            return "unsolvable", [], spent + search.nodes
        if found == "timeout":
            status = "timeout"
        searches.append(search)
    return status, searches, spent


def _restarts(nbr: IntArray, starts: IntArray, goals: IntArray, dist: Distances, seed: int, deadline: float,
              node_limit: int | None, rotations: bool = True) -> tuple[str, _Search, int]:
    """One group's search with restarts: attempt ``k`` gets ``RESTART_NODES * 2**k`` nodes and seed
    ``seed + k``, until one is solved, one exhausts its space (unsolvable: no restart can change
    that), or the time or node budget is spent. DFS with random tie breaks can dive into a part
    of the configuration space that holds no solution; a fresh order often avoids it, and the
    doubling keeps the search complete in the limit.

    Returns:
        The status, the last attempt's search, and the nodes of the attempts before it.
    """
    wasted, budget, k = 0, RESTART_NODES, 0
    while True:
        search = _Search(nbr, starts, goals, dist, seed + k, rotations=rotations)
        cap = budget if node_limit is None else min(budget, node_limit - wasted)
        found = search.run(deadline, cap)
        out_of_nodes = node_limit is not None and wasted + search.nodes >= node_limit
        if found != "timeout" or time.perf_counter() >= deadline or out_of_nodes:
            return found, search, wasted
        wasted += search.nodes
        budget, k = budget * 2, k + 1


def _refine(searches: list[_Search], deadline: float, node_limit: int | None) -> None:
    """LaCAM* on each group, longest plan first, down to the longest plan of the others."""
    for s in sorted(searches, key=lambda s: -len(s.plan())):
        floor = max((len(o.plan()) - 1 for o in searches if o is not s), default=0)
        s.run(deadline, node_limit, floor)


def _combine(plans: list[IntArray], groups: list[IntArray], n: int) -> IntArray:
    """One ``(T + 1, n)`` plan from the groups' plans, each held on its goals after it ends."""
    length = max((len(p) for p in plans), default=1)
    out = np.zeros((length, n), dtype=np.int64)
    for p, g in zip(plans, groups):
        out[:, g] = np.concatenate([p, np.repeat(p[-1:], length - len(p), axis=0)])
    return out
