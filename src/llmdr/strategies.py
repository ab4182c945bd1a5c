"""Deadlock resolution: the ``Resolver`` protocol and strategized PIBT (Algorithm 2).

Roles and their priority classes, highest first:

* **lead** - in each ``leader`` group, the member farthest (BFS) from its goal; it
  moves along the shortest path. A lead keeps its role until it arrives; then the
  farthest member still off its goal takes over (ties: lower id). With
  ``block_cost > 0`` (our extension; 0 is the paper's plain shortest path) the lead's
  path is planned when it takes the role, with each cell held by an agent on its goal
  or by another member of its group costing ``block_cost`` extra steps: the lead
  goes around a parked agent rather than pushing it out of a dead-end corridor.
* **radiate** - every member of a ``radiation`` group; moves away from the group's
  mean position at the start of the resolution (Manhattan distance, farther first).
* **free** - agents in no group; follow the base policy's probabilities.
* **yield** - the other members of a leader group; prefer to stay, then follow the
  base policy (PIBT may still push them out of a lead's way). Once every member of a
  leader group is on its goal the group dissolves and its agents are free again.

Within a class, agents farther from their goals plan first; remaining ties are broken by a
fixed random order of the agents drawn from the run's seed (``seed``), as PIBT's own
tie-breaks are, and the joint search breaks ties between equally good plans with it too.

Recurring deadlocks escalate (our extension; ``escalate=False`` is the paper's
behaviour). A group is *recurring* when one of its members was in a group at a
resolution that started at most ``memory`` steps before; each recurrence is a strike:

1. strike 1: a ``radiation`` group is resolved as ``leader`` instead;
2. strike 2 and later: a group of up to 3 agents, with its neighbours within distance 2
   added up to 3 agents (:func:`knot_agents`), gets an exact local joint plan
   (:func:`llmdr.joint.joint_plan`; role ``planned``), executed as fixed moves that
   PIBT plans everyone else around; larger groups, or when no plan is found, ``leader``.
   At most :data:`JOINT_TRIES` joint searches per resolution (in the detector's group
   order): in a jammed fleet the knots beyond them get ``leader``.
3. with ``complete`` (our extension; off in the paper's loop, and only with ``escalate``):
   from strike 3 on, a knot that the joint search does not take (more than 3 agents, or
   no joint plan) is planned with LaCAM (:func:`llmdr.lacam.solve`) in a local region
   around it (:func:`llmdr.knots.make_knot`: up to :data:`KNOT_LIMIT` agents, the others
   held), within :data:`LACAM_NODES` nodes (and :data:`LACAM_SECONDS` seconds). Strike 2
   still goes to the joint search or ``leader``: planning a knot the leader would have
   untied cost makespan on ``den312d`` (measured). The plan runs as fixed moves (role
   ``planned``) until the knot's agents stand on their local goals; then the policy has
   them again. When LaCAM finds no plan, its knot's agents are not planned with LaCAM
   again for ``memory`` steps (a knot beyond the budget would cost it at every
   recurrence). :meth:`StrategizedPibt.start_notes` tells which planner took which knot.
4. also with ``complete``, at the start of any resolution: when the team has made no
   progress for :data:`STALL_STEPS` steps (no more agents on their goals, no smaller sum of
   distances), falls behind (its makespan bound grows, :data:`LAG_WINDOW`; sooner on maps of one-wide corridors,
   :data:`CORRIDOR_SHARE`), or the episode is short of steps (fewer left than :data:`DEADLINE_FACTOR`
   times the longest distance to go, and LaCAM's plan of everyone from here needs at least
   :data:`DEADLINE_FIT` of them), LaCAM plans every agent to its goal and the plan runs to
   its end (role ``planned``; an agent on its goal is held to it too, or a policy that steps off its goal
   could undo it at every step). With :data:`RELEASE`, an agent whose way to its goal in the plan is its
   own (no other agent's script holds a cell of it, or only before the agent gets there) and that arrives
   at least :data:`RELEASE_SLACK` steps before the plan ends is handed back to the policy, which moves it
   only to cells no script still holds (and, once it could no longer arrive when the plan had it arrive,
   leads it along its shortest path): the plan runs as before, and the policy drives the agents it does
   not need (measured on ``den312d``: the same EL, a larger share for the policy; not on maps of one-wide
   corridors, where it cost EL, nor for teams of more than :data:`RELEASE_AGENTS`).
   This is what makes LLMDR solve what LaCAM solves on maps of
   long one-wide corridors, where the policy is slow rather than deadlocked; with slack
   left, the policy keeps the wheel. The stall and lag checks also run between resolutions
   (:meth:`StrategizedPibt.plan_between`: before every look-ahead, and at every step a knot plan
   runs past its resolution's length): a team that falls behind with no deadlock in any window
   got its plan late (measured on the corridor maps). Such a resolution has no groups; its
   ``decided_by`` is ``progress+lacam``.

5. with ``pace`` (our extension; off in the paper's loop): at every step, an agent that sets the
   episode's makespan (off its goal and farthest from it: every step it loses is a step of EL)
   and is in no group plans in the lead's class, so that no free, radiating or yielding agent
   pushes it back; when the base policy's first choice for it does not shorten its distance, it
   is led (role ``lead``) along its shortest path for that step. Measured on ``paper100``, the
   last-arriving agent's own detours were most of the gap between EL and the lower bound.

The fixed moves of every plan are dropped as soon as PIBT cannot honour one of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from itertools import count
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from llmdr.detection import DeadlockGroup
from llmdr.distances import action_cells
from llmdr.env import Env
from llmdr.generators import corridor_share
from llmdr.grid import Grid
from llmdr.instance import lower_bound
from llmdr.joint import joint_plan
from llmdr.knots import make_knot
from llmdr.lacam import LacamResult, runnable
from llmdr.lacam import solve as lacam_solve
from llmdr.native import native
from llmdr.pibt import PibtFailure, on_map_step
from llmdr.scripts import Scripts
from llmdr.types import Action, BoolArray, FloatArray, IntArray, Role, Strategy

DISSOLVED = -2  # a leader group whose members have all arrived
CLASS_RANK = {Role.PLANNED: 4.0, Role.LEAD: 3.0, Role.RADIATE: 2.0, Role.FREE: 1.0, Role.YIELD: 0.0}
JOINT_SIZE = 3  # knots of up to this many agents go to the joint search first
JOINT_TRIES = 8  # joint searches per resolution at most (a jammed fleet's other knots get a leader)
KNOT_LIMIT = 6  # agents in a LaCAM knot at most
KNOT_RADIUS = 3  # its region: cells within this BFS distance of the core's cells and paths
KNOT_PATH = 8  # the first cells of each core agent's shortest path to its goal
KNOT_CELLS = 150  # the region's size limit
KNOT_STEPS = 48  # a knot's LaCAM plan runs for at most this many steps (a long one holds the whole resolution)
KNOT_GROWTH = 3  # a region LaCAM proves too tight is tried once more this many times larger
LACAM_NODES = 1_000  # LaCAM's node budget per knot: the bound that decides (same plans on every machine)
STALL_STEPS = 48  # no progress for this many steps: LaCAM plans every agent to its goal
DEADLINE_FACTOR = 2.0  # fewer steps left than this times the longest distance to go: the same
DEADLINE_FIT = 0.75  # ... and LaCAM's plan from here needs at least this share of the steps left,
PACE_MARGIN = 1.25  # or the team, at its pace of shortening that plan, would need this much more than the steps left
GLOBAL_NODES = 20_000  # that plan's node budget
LAG_WINDOW = 32  # the makespan bound (step + longest distance) grew more than LAG_RATE per step over this many steps:
LAG_RATE = 0.25  # the team is falling behind; LaCAM then plans every agent from here, refined, and the plan is fixed
LAG_OVER = 1.1  # only once that bound exceeds this times the instance's lower bound (the makespan is being lost)
CORRIDOR_SHARE = 0.6  # a map with at least this share of corridor cells (llmdr.generators.corridor_share) is checked
CORRIDOR_LAG_WINDOW = 16  # for lag sooner: growth over this many steps, ...
CORRIDOR_LAG_RATE = 0.1  # ... more than this per step, ...
CORRIDOR_LAG_OVER = 1.0  # ... once the bound exceeds the lower bound (agents in one-wide corridors cannot pass each
# other, so a step the makespan-critical agent loses there is not made up by the policy later: measured on maze,
# street and staircase maps of seeds the setting was not chosen on; on open maps the policy does catch up, and
# planning the team sooner there cost the policy's share for no gain in EL)
LAG_AGENT_NODES = 3_200_000  # the refined plan's budget in agent-configurations (50,000 nodes of 64 agents): the bound
LAG_BETWEEN = True  # the stall and lag checks run between resolutions too (plan_between), not only when a deadlock is found
LAG_SECONDS = 10.0  # that decides, the same plans on every machine; this time limit is only a safety net
LACAM_SECONDS = 2.0  # its time budget, only a safety net (1,000 nodes of 10 agents take about 1 s here)
EVERYONE_SEEDS = 1  # a refined plan of everyone is searched with this many seeds (the budget each), the shortest kept
RELEASE = True  # a plan of everyone hands an agent on its way back to the policy once no other script holds a cell of
RELEASE_SLACK = 8  # its way to its goal and it arrives at least this many steps before the plan ends (not the agents
RELEASE_EVERY = 4  # that set its makespan); checked this often; the policy then moves it only to cells no script holds
RELEASE_AGENTS = 64  # only in a plan of at most this many agents: on generated warehouses handing agents back cost
# nothing at 64 agents, but EL +1.0 and 1.7x LLMDR's time per step at 128 (the policy is asked at every step of the
# plan) and EL +3.6 and 1.5x at 256 (resolver_speed.py, RELEASE on and off in one run),
# and not on a map of one-wide corridors (corridor_map: an agent handed back that loses a step there cannot make it up;
# measured: 2-5 steps of EL on the maze and staircase maps)
RELEASE_TRAILING = True  # a way that only follows other scripts through their cells counts as the agent's own too
REFINE_EVERY = 16  # while a plan of everyone runs, LaCAM plans again from the current state this often (0: never),
# with the lagging plan's budget; a shorter plan replaces it (LaCAM's plans from one state vary with the seed, and
# from a later state of the same plan it finds shorter ones: an anytime search along the plan being executed)


def knot_agents(env: Env, members: Sequence[int], reach: int = 2, limit: int = 3) -> tuple[int, ...]:
    """A group plus the agents next to it (within Manhattan ``reach``), nearest first, up to ``limit``.

    A lone deadlocked agent is often held by a neighbour that the window does not show as
    deadlocked (it moves back and forth); a joint plan must include that neighbour.
    """
    if len(members) >= limit:
        return tuple(members)
    pos = env.positions
    gap = np.abs(pos[:, None, :] - pos[None, list(members), :]).sum(axis=2).min(axis=1)
    gap[list(members)] = -1
    near = np.flatnonzero((gap > 0) & (gap <= reach))  # members are at -1
    extra = near[np.argsort(gap[near], kind="stable")][: limit - len(members)]  # nearest first, ties by index
    return tuple(members) + tuple(extra.tolist())


@dataclass(frozen=True)
class CellGraph:
    """The map's moves as a sparse directed graph (one edge per legal non-stay move), built once per map.

    Attributes:
        key: the map's :attr:`~llmdr.grid.Grid.key`.
        matrix: ``(num_cells, num_cells)`` CSR matrix, row ``u`` listing the cells next to ``u``;
            its weights are rewritten by each :meth:`distances` call.
        rows: ``(num_edges,)`` the row (source cell) of each stored edge.
        table: ``(num_cells, 4)`` int64, each cell's neighbour per non-stay action, -1 where blocked
            (read by the compiled field).
        width: the map's columns (flat cells are row-major).
    """

    key: bytes
    matrix: csr_matrix
    rows: IntArray
    table: IntArray
    width: int

    @classmethod
    def of(cls, env: Env) -> CellGraph:
        """The graph of ``env``'s map, built once per map and kept for the next episodes on it (the
        :data:`GRAPH_CACHE` latest maps)."""
        key = env.grid.key
        graph = _graphs.pop(key, None) or cls.build(env)
        _graphs[key] = graph
        while len(_graphs) > GRAPH_CACHE:
            del _graphs[next(iter(_graphs))]
        return graph

    @classmethod
    def build(cls, env: Env) -> CellGraph:
        nbr = env.neighbours[:, 1:]
        ok = nbr >= 0
        rows = np.repeat(np.arange(env.num_cells), ok.sum(axis=1))
        indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=1))]).astype(np.int32)
        matrix = csr_matrix((np.ones(len(rows)), nbr[ok].astype(np.int32), indptr), shape=(env.num_cells,) * 2)
        return cls(env.grid.key, matrix, rows, np.ascontiguousarray(nbr, dtype=np.int64), env.width)

    @property
    def num_cells(self) -> int:
        return int(self.matrix.shape[0])

    def distances(self, goal: int, step_cost: FloatArray, limit: float, toward: tuple[int, float] | None = None) -> FloatArray:
        """``(num_cells,)`` cost of reaching ``goal`` from each cell when entering cell ``u`` costs
        ``step_cost[u]``: exact where it is at most ``limit``, ``inf`` elsewhere (Dijkstra from the goal).

        ``toward=(anchor, slack)``: an A* from the goal toward the flat cell ``anchor`` instead, keyed by
        ``g(v) + h(v)`` with ``h(v) = min(step_cost) * |v - anchor|_1``, that stops once it has passed
        ``g(anchor) + slack``: exact on the cells with ``g(v) + h(v) <= g(anchor) + slack`` (the ellipse
        between the goal and the anchor), ``inf`` on the others.

        Compiled when built (``llmdr._lacam.cost_field``, the same float64 values as scipy's ``dijkstra``,
        which ``LLMDR_LEAD=python`` runs instead, then keeps the same cells)."""
        module = native("LLMDR_LEAD")
        if module is not None:
            out = np.empty(self.num_cells)
            cost = np.ascontiguousarray(step_cost, dtype=np.float64)
            if toward is None:
                module.cost_field(self.table, cost, int(goal), float(limit), out)
            else:
                module.cost_field(self.table, cost, int(goal), float(limit), out, int(toward[0]), self.width, float(toward[1]))
            return out
        if (np.asarray(step_cost) < 0).any() or np.isnan(step_cost).any():
            raise ValueError("CellGraph.distances: a step cost is negative or NaN")
        self.matrix.data[:] = step_cost[self.rows]
        out = np.asarray(dijkstra(self.matrix, directed=True, indices=goal, limit=limit))
        if toward is None:
            return out
        anchor, slack = int(toward[0]), float(toward[1])
        row, col = np.divmod(np.arange(self.num_cells), self.width)
        keys = out + float(np.min(step_cost)) * (np.abs(row - anchor // self.width) + np.abs(col - anchor % self.width)).astype(np.float64)
        return np.where(keys <= out[anchor] + slack, out, np.inf)


def corridor_map(grid: Grid) -> bool:
    """Whether ``grid`` is a map of one-wide corridors: at least :data:`CORRIDOR_SHARE` of its free cells have at
    most two free neighbours (:func:`llmdr.generators.corridor_share`)."""
    return corridor_share(grid) >= CORRIDOR_SHARE


def lag_check(grid: Grid) -> tuple[int, float, float]:
    """The lag check's ``(window, rate, multiple of the lower bound)`` on ``grid``: :data:`CORRIDOR_LAG_WINDOW`,
    :data:`CORRIDOR_LAG_RATE` and :data:`CORRIDOR_LAG_OVER` on a :func:`corridor_map`, :data:`LAG_WINDOW`,
    :data:`LAG_RATE` and :data:`LAG_OVER` on others."""
    if corridor_map(grid):
        return CORRIDOR_LAG_WINDOW, CORRIDOR_LAG_RATE, CORRIDOR_LAG_OVER
    return LAG_WINDOW, LAG_RATE, LAG_OVER


GRAPH_CACHE = 2  # maps whose CellGraph is kept between episodes
_graphs: dict[bytes, CellGraph] = {}  # grid key -> graph, oldest first


class LeadField:
    """A lead's cost-to-go field, computed only between its goal and the lead.

    The field (surcharge of a cell plus the weighted distance from it to the goal) is an A* from
    the goal toward the lead's cell (:meth:`CellGraph.distances` with ``toward``): exact on every
    cell whose distance plus its Manhattan distance to that cell is at most the lead's own distance
    plus ``2 + block_cost`` (one surcharged step and one of Manhattan distance), which holds for the
    lead's neighbours wherever it stands on a shortest path from there. The lead's moves read the
    field at its neighbour cells only; when one of them is outside (the lead was pushed away),
    :meth:`after` searches again toward the lead's new cell: the lead's choices are those of the
    full map's field. The field is kept as the cells the search settled (``cells``, sorted, and
    ``values``), so a field costs the cells it reaches, not the map.

    Args:
        graph: the map's graph; goal: the goal's flat cell.
        blocked: flat cells that cost ``block_cost`` extra to enter.
        block_cost: the surcharge; anchor: the lead's flat cell.
    """

    def __init__(self, graph: CellGraph, goal: int, blocked: IntArray, block_cost: float, anchor: int) -> None:
        self.graph, self.goal, self.block_cost = graph, goal, float(block_cost)
        self.blocked = np.ascontiguousarray(blocked, dtype=np.int64).reshape(-1)
        self.anchor = int(anchor)
        self.cells, self.values = self._compute()

    def _compute(self) -> tuple[IntArray, FloatArray]:
        """The field on the cells the A* settles: ``(cells, values)``, cells sorted (every other cell: ``inf``).
        Compiled when built (``llmdr._lacam.lead_field``: no array of the map's size per call);
        ``LLMDR_LEAD=python`` cuts :meth:`CellGraph.distances`' field to its finite cells (the same values)."""
        slack = 2.0 + self.block_cost
        module = native("LLMDR_LEAD")
        if module is not None:
            raw_cells, raw_values = module.lead_field(self.graph.table, int(self.goal), self.blocked, self.block_cost,
                                                      self.anchor, self.graph.width, slack)
            cells, values = np.frombuffer(raw_cells, dtype=np.int64), np.frombuffer(raw_values, dtype=np.float64)
        else:
            extra = np.zeros(self.graph.num_cells)
            extra[self.blocked] = self.block_cost
            dense = self.graph.distances(self.goal, 1.0 + extra, np.inf, toward=(self.anchor, slack)) + extra
            cells = np.flatnonzero(np.isfinite(dense))
            values = dense[cells]
        order = np.argsort(cells, kind="stable")
        self.serial = next(_FIELD_SERIALS)  # these cells and values, as :class:`LeadLookup` keys them
        return cells[order], values[order]

    def at(self, cells: IntArray) -> FloatArray:
        """The field at flat ``cells`` (``inf`` where the search did not settle them)."""
        return settled_values(self.cells, self.values, np.asarray(cells, dtype=np.int64))

    def after(self, cell: int, nxt: IntArray) -> FloatArray:
        """The field at ``nxt`` (the cells after each action of a lead on ``cell``), searched again if needed."""
        values = self.at(nxt)
        if not np.isfinite(values).all() and cell != self.anchor:
            self.anchor = int(cell)
            self.cells, self.values = self._compute()
            values = self.at(nxt)
        return values


def settled_values(keys: IntArray, values: FloatArray, query: IntArray) -> FloatArray:
    """``values`` at the ``query`` keys (any shape) of the ascending ``keys``; ``inf`` where a key is not there."""
    if not len(keys):
        return np.full(query.shape, np.inf)
    i = np.minimum(np.searchsorted(keys, query), len(keys) - 1)
    return np.where(keys[i] == query, values[i], np.inf)


_FIELD_SERIALS = count()  # a LeadField's serial, new at each search


class LeadLookup:
    """The fields of a resolution step's leads looked up together: row ``i`` of :meth:`after` is
    ``fields[i].after(cells[i], nxt[i])``, by one search over the fields' cells (each keyed by its row), and
    :meth:`LeadField.after` only for a lead whose next cells its field lacks. The stacked cells are kept while
    the next step asks the same fields (a resolution's leads keep theirs for several steps)."""

    def __init__(self) -> None:
        self._serials: tuple[int, ...] = ()
        self._keys = np.zeros(0, dtype=np.int64)
        self._values = np.zeros(0)

    def after(self, fields: Sequence[LeadField], cells: Sequence[int], nxt: IntArray) -> FloatArray:
        """``(len(fields), A)`` field values at the next cells ``nxt`` of leads on ``cells`` (fields of one map)."""
        if not fields:
            return np.zeros((0, nxt.shape[1]))
        offset = np.arange(len(fields), dtype=np.int64) * fields[0].graph.num_cells
        serials = tuple(f.serial for f in fields)
        if serials != self._serials:
            self._keys = np.concatenate([f.cells for f in fields]) + np.repeat(offset, [len(f.cells) for f in fields])
            self._values = np.concatenate([f.values for f in fields])
            self._serials = serials
        out = settled_values(self._keys, self._values, nxt + offset[:, None])
        for row in np.flatnonzero(~np.isfinite(out).all(axis=1)).tolist():  # a lead pushed off its field's cells
            out[row] = fields[row].after(int(cells[row]), nxt[row])
        return out


@runtime_checkable
class Resolver(Protocol):
    """Turns deadlock groups into collision-free joint moves, one step at a time."""

    name: str

    def reset(self) -> None:
        """Forget everything of the previous episode (called before each episode)."""

    def start(self, env: Env, groups: Sequence[DeadlockGroup]) -> None:
        """Begin resolving ``groups`` from the environment's current state."""

    def step(self, env: Env, probs: FloatArray) -> IntArray:
        """``(num_agents,)`` flat next cells given the base policy's ``(num_agents, 5)`` probabilities."""
        ...

    def roles(self) -> dict[int, Role]:
        """The current role of every agent in a group (agents not listed are free)."""
        ...

    def pending(self) -> int:
        """Steps the resolver still needs beyond the plan length (0 when none)."""
        ...


@runtime_checkable
class FixedStep(Protocol):
    """The optional hook of a resolver whose next step may not need the policy's output."""

    def fixed_step(self, env: Env) -> IntArray | None:
        """``(num_agents,)`` flat next cells when every agent's move is fixed already (the step is taken,
        as :meth:`Resolver.step` would take it); ``None`` when the step needs the policy (nothing changed)."""
        ...


def fixed_step(resolver: Resolver, env: Env) -> IntArray | None:
    """``resolver.fixed_step(env)`` when the resolver has that hook, else ``None``."""
    hook = getattr(resolver, "fixed_step", None)  # not isinstance(resolver, FixedStep): that check is slow
    return hook(env) if callable(hook) else None


def plan_between(resolver: Resolver, env: Env) -> bool:
    """``resolver.plan_between(env)`` when the resolver has that optional hook (a plan fixed between
    resolutions, see :meth:`StrategizedPibt.plan_between`), else ``False``."""
    hook = getattr(resolver, "plan_between", None)
    return bool(hook(env)) if callable(hook) else False


class StrategizedPibt:
    """The paper's resolver: roles set agent priorities and action orders; PIBT makes them safe."""

    name = "strategized-pibt"

    def __init__(self, block_cost: float = 10.0, escalate: bool = True, memory: int = 40, seed: int = 0,
                 complete: bool = True, pace: bool = True) -> None:
        self.block_cost = block_cost
        self.escalate = escalate
        self.memory = memory
        self.complete = complete
        self.pace = pace
        self.seed = int(seed)
        self.reset()

    def settings(self) -> dict[str, float | bool | int]:
        """The settings that decide the resolution (recorded in the run's config)."""
        return {"block_cost": float(self.block_cost), "escalate": self.escalate, "memory": self.memory,
                "complete": self.complete, "pace": self.pace}

    def reseed(self, seed: int) -> None:
        """Seed the tie-break order of agents and the joint search's choice between equal plans."""
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Forget the previous episode: strikes, plans, groups, roles; restart the seeded randomness."""
        self._rng = np.random.default_rng(self.seed)
        self._joint_tries = 0
        self._tie: FloatArray | None = None
        self._strikes: dict[int, int] = {}
        self._last_seen: dict[int, int] = {}
        self._scripts = Scripts()
        self._notes: list[dict[str, Any]] = []
        self._lacam_failed: dict[int, int] = {}  # agent -> step of its knot's last failed LaCAM try
        self._global_failed = -(10**9)  # step of the last failed plan of everyone
        self._best: tuple[int, int] | None = None  # the best progress seen: (agents on goal, -sum of distances)
        self._best_step = 0
        self._probe: tuple[int, int] | None = None  # (step, makespan) of the episode's first plan of everyone
        self._everyone_at: int | None = None  # step the running plan of everyone was fixed or last tried again (_refine)
        self._refine_gap = REFINE_EVERY  # steps to the next try (doubled after each try that found no shorter plan)
        self._bounds: list[tuple[int, int]] = []  # (step, makespan bound) at each resolution within the lag window
        self._lag: tuple[int, float, float] | None = None  # the episode's map's lag check (lag_check)
        self._corridor: bool | None = None  # whether the episode's map is one of one-wide corridors (corridor_map)
        self._lead_fields: dict[int, LeadField] = {}
        self._lookup = LeadLookup()
        self._everyone = False  # whether the scripts are a plan of everyone (some of its agents may be handed back)
        self._hands_back = False  # whether that plan hands agents back (a team of at most RELEASE_AGENTS)
        self._handed: BoolArray = np.zeros(0, dtype=bool)  # the agents a script was handed back from (_release), this resolution
        self._due = np.zeros(0, dtype=np.int64)  # the step each of them arrives at in the plan
        self._reserved: BoolArray = np.zeros(0, dtype=bool)  # the cells the scripts held at the last check
        self._released_at = -(10**9)  # the step of that check
        self._decides: tuple[IntArray, tuple[int, int], bool] | None = None  # decides_all's last answer, and for what
        self._started = False  # whether a resolution started this episode (plan_between waits for one)
        self._groups: list[DeadlockGroup] = []
        self._centers: list[FloatArray] = []
        self._leads: list[int] = []
        self._roles: dict[int, Role] = {}

    def _tie_break(self, num_agents: int) -> FloatArray:
        """``(num_agents,)`` fixed random offsets in ``[0, 1)`` (drawn once per team size)."""
        if self._tie is None or len(self._tie) != num_agents:
            self._tie = np.random.default_rng(self.seed).random(num_agents)
        return self._tie

    def start(self, env: Env, groups: Sequence[DeadlockGroup]) -> None:
        self._started = True
        self._scripts.clear(env.num_agents)
        self._hand_back_none(env)
        self._everyone_at = None
        self._notes = []
        self._joint_tries = 0
        if self.complete and self.escalate:
            to_go = env.distances.of(env.positions)  # (num_agents,) distance of each agent to its goal
            stalled = self._stalled(env, to_go)
            lagging = self._lagging(env, to_go)
            if (stalled or lagging or self._behind(env, to_go)) and self._plan_everyone(env, stalled, lagging):
                groups = ()  # every agent follows the plan
        self._set_groups(env, [g for g in (self._escalate(env, g) for g in groups) if g is not None])

    def _set_groups(self, env: Env, groups: list[DeadlockGroup]) -> None:
        """Resolve ``groups`` from here: their centres, no leads, roles or lead fields yet."""
        self._groups = groups
        self._centers = [env.positions[list(g.agent_ids)].mean(axis=0) for g in groups]
        self._leads = [-1] * len(groups)
        self._roles = {}
        self._lead_fields = {}

    def plan_between(self, env: Env) -> bool:
        """Between resolutions (before a look-ahead): whether the team stalls or lags (:meth:`_stalled`,
        :meth:`_lagging`) and a plan of every agent was fixed for it (:meth:`_plan_everyone`). Then the caller
        runs a resolution with no groups (the plan runs to its end; :meth:`start_notes` tells about it). Only with
        ``complete`` and ``escalate``; also checked at the start of every resolution (:meth:`start`).

        A team can fall behind with no deadlock in any window (agents that wander in long corridors): checked
        only when a deadlock was found, its plan would come many steps late. Only once the episode has had a
        resolution (:meth:`start`): a loop whose detector never reports a deadlock (``none``) stays the base policy.

        While a plan of everyone runs, LaCAM plans again from the current state (:meth:`_refine`) and a shorter
        plan replaces it: the same answer (a resolution with no groups follows)."""
        if not (self.complete and self.escalate and LAG_BETWEEN and self._started):
            return False
        if self._everyone_runs(env):
            return self._refine(env)
        to_go = env.distances.of(env.positions)
        stalled, lagging = self._stalled(env, to_go), self._lagging(env, to_go)
        if not (stalled or lagging):
            return False
        notes, self._notes = self._notes, []
        if not self._plan_everyone(env, stalled, lagging):  # the scripts of a running resolution stay
            self._notes = notes
            return False
        self._joint_tries = 0
        self._set_groups(env, [])
        return True

    def _strike(self, env: Env, group: DeadlockGroup) -> int:
        """Count this group's recurrence and remember its members."""
        now = env.step_count
        recent = [a for a in group.agent_ids if now - self._last_seen.get(a, -(10**9)) <= self.memory]
        strikes = 1 + max(self._strikes.get(a, 0) for a in recent) if recent else 0
        for a in group.agent_ids:
            self._strikes[a] = strikes
            self._last_seen[a] = now
        return strikes

    def _escalate(self, env: Env, group: DeadlockGroup) -> DeadlockGroup | None:
        """The group to resolve after escalation, or ``None`` when a plan takes it over."""
        strikes = self._strike(env, group)
        if not self.escalate or strikes == 0:
            return group
        if strikes >= 2 and self._plan(env, group, strikes):
            return None
        return DeadlockGroup(group.agent_ids, Strategy.LEADER)

    def _plan(self, env: Env, group: DeadlockGroup, strikes: int) -> bool:
        """Fix moves for a recurring knot; whether a plan was fixed.

        The joint search takes knots of up to :data:`JOINT_SIZE` agents; from strike 3 on,
        LaCAM (with ``complete``) the others and those the joint search cannot plan, unless
        it failed on one of the knot's agents within ``memory``.
        """
        knot = tuple(a for a in knot_agents(env, group.agent_ids) if a not in self._scripts)
        now = env.step_count
        lacam = self.complete and strikes >= 3 and bool(knot) and all(
            now - self._lacam_failed.get(a, -(10**9)) > self.memory for a in knot)
        joint = 0 < len(knot) <= JOINT_SIZE and self._joint_tries < JOINT_TRIES
        for planner in ("joint", "lacam"):
            if planner == "joint" and joint and self._plan_joint(env, knot):
                return True
            if planner == "lacam" and lacam:
                if self._plan_lacam(env, knot):
                    return True
                self._lacam_failed.update({a: now for a in knot})
        return False

    def _stalled(self, env: Env, to_go: IntArray) -> bool:
        """Whether the team has made no progress for :data:`STALL_STEPS` steps: neither more agents
        on their goals nor a smaller sum of the distances ``to_go`` than its best so far."""
        progress = (int((to_go == 0).sum()), -int(to_go.sum()))
        if self._best is None or progress > self._best:
            self._best, self._best_step = progress, env.step_count
        return env.step_count - self._best_step >= STALL_STEPS

    def _lagging(self, env: Env, to_go: IntArray) -> bool:
        """Whether the makespan bound ``step + max(to_go)`` has grown more than the rate per step since a window of
        steps ago (the last check at least that old) and now exceeds a multiple of the instance's lower bound: the
        window, rate and multiple of :func:`lag_check` for the episode's map."""
        if self._lag is None:
            self._lag = lag_check(env.instance.grid)
        window, rate, over = self._lag
        now, bound = env.step_count, env.step_count + int(to_go.max(initial=0))
        history = self._bounds
        while len(history) > 1 and history[1][0] <= now - window:
            history.pop(0)  # keep one entry at least a window old
        if not history or history[-1][0] != now:  # checked again at the same step (plan_between, then start)
            history.append((now, bound))
        then, before = history[0]
        return (now - then >= window and bound - before > rate * (now - then)
                and bound > over * lower_bound(env.instance))  # the bound's table lookup last: it is the dearest test

    def _behind(self, env: Env, to_go: IntArray) -> bool:
        """Whether the steps left are fewer than :data:`DEADLINE_FACTOR` times the longest distance
        ``to_go`` (then :meth:`_plan_everyone` checks that the episode is really short of steps)."""
        left = env.instance.max_steps - env.step_count
        return left < DEADLINE_FACTOR * int(to_go.max(initial=0))

    def _slow(self, now: int, steps: int, left: int) -> bool:
        """Whether, at the pace the team has shortened LaCAM's plan of everyone since the first such
        plan of the episode (``steps`` now), the policy would need more than the ``left`` steps
        (with :data:`PACE_MARGIN` to spare)."""
        if self._probe is None:
            self._probe = (now, steps)
            return False
        then, before = self._probe
        if now == then:
            return False
        pace = (before - steps) / (now - then)
        return pace <= 0 or PACE_MARGIN * steps / pace > left

    def _plan_everyone(self, env: Env, stalled: bool, lagging: bool = False) -> bool:
        """Plan every agent to its goal with LaCAM from here; whether the plan was fixed (it
        replaces the scripts).

        * ``stalled``: the plan is fixed whenever LaCAM finds one.
        * ``lagging`` (:meth:`_lagging`): LaCAM refines its plan within :data:`LAG_AGENT_NODES` (a team too large
          for more than :data:`GLOBAL_NODES` nodes in it gets the first plan), and the plan is fixed whatever its
          length: a team that lags is losing makespan at every step, and a plan refused as too long (earlier
          versions refused one of more than twice the longest distance to go) was measured to cost more than it
          saved, an episode on a staircase map included, which the policy then failed to finish in time.
        * neither (only short of steps): the plan is fixed only when it fits in the steps left and needs at least
          :data:`DEADLINE_FIT` of them, or the team shortens that plan too slowly to finish in them
          (:meth:`_slow`): with more slack the policy keeps the wheel.

        Tried at most once per ``memory`` steps after a failure."""
        now = env.step_count
        if now - self._global_failed <= self.memory:
            return False
        lag = lagging and not stalled
        team, found = self._solve_everyone(env, lag)
        steps = 0 if found.plan is None else len(found.plan) - 1
        left = env.instance.max_steps - now
        if not lag and steps > 0 and not stalled and not (steps <= left and (steps >= DEADLINE_FIT * left or self._slow(now, steps, left))):
            return False  # slack left at the policy's pace, or it cannot finish anyway: nothing planned
        if not self._fix_everyone(env, team, found, "stall" if stalled else "lag" if lagging else "deadline"):
            self._global_failed = now
            return False
        return True

    def _solve_everyone(self, env: Env, refine: bool) -> tuple[IntArray, LacamResult]:
        """LaCAM's plan of every agent on the map from here: with ``refine``, refined within :data:`LAG_AGENT_NODES`
        (a team too large for more than :data:`GLOBAL_NODES` nodes in it gets the first plan); else the first plan."""
        team = np.flatnonzero(env.active)  # every agent on the map (agents that left it block nothing)
        dist = env.distances.rows() if len(team) == env.num_agents else env.distances.rows(team.tolist())
        budget = LAG_AGENT_NODES // max(1, len(team))
        refine = refine and budget > GLOBAL_NODES  # a large team (over 160 agents) gets LaCAM's first plan, as before
        best: LacamResult | None = None
        for k in range(max(1, EVERYONE_SEEDS) if refine else 1):
            found = runnable(env, team, lacam_solve(
                env.neighbours, env.flat_positions[team], env.goal_flat[team], dist, time_limit=LACAM_SECONDS,
                node_limit=budget if refine else GLOBAL_NODES, seed=self.seed * 1_000_003 + env.step_count + 7919 * k,
                refine=LAG_SECONDS if refine else 0.0, rotations=not env.follow_lower_only))
            if best is None or (found.plan is not None and (best.plan is None or len(found.plan) < len(best.plan))):
                best = found
        assert best is not None
        return team, best

    def _fix_everyone(self, env: Env, team: IntArray, found: LacamResult, trigger: str,
                      replaces: int | None = None) -> bool:
        """Note the plan of everyone ``found`` (``trigger``; ``replaces``: the steps the plan it would replace had
        left) and fix it unless there is none or the environment's rules would cut it; whether it was fixed."""
        steps = 0 if found.plan is None else len(found.plan) - 1
        note = {"planner": "lacam", "agents": team.tolist(), "status": found.status, "steps": steps,
                "region": env.num_cells, "nodes": found.nodes, "seconds": round(found.seconds, 4), "trigger": trigger}
        self._notes.append(note if replaces is None else {**note, "replaces": replaces})
        if found.plan is None or steps == 0:  # a plan the environment's rules cannot run has status cut
            return False
        self._scripts.clear()
        self._scripts.add(team, found.plan[1:])  # every agent held to the plan (until _release hands it back)
        if replaces is None:
            self._refine_gap = REFINE_EVERY
        self._everyone_at = env.step_count
        self._hand_back_none(env)
        self._everyone = True
        if self._corridor is None:
            self._corridor = corridor_map(env.instance.grid)
        self._hands_back = len(team) <= RELEASE_AGENTS and not self._corridor
        self._release(env)
        return True

    def _hand_back_none(self, env: Env) -> None:
        """New scripts: no agent handed back yet, the first check at the next step."""
        self._everyone = False
        self._handed = np.zeros(env.num_agents, dtype=bool)
        self._due = np.zeros(env.num_agents, dtype=np.int64)
        self._released_at = -(10**9)

    def _any_handed(self, env: Env) -> bool:
        """Whether the running scripts handed an agent back (:meth:`_release`)."""
        return bool(len(self._scripts)) and len(self._handed) == env.num_agents and bool(self._handed.any())

    def _everyone_runs(self, env: Env) -> bool:
        """Whether a plan of everyone runs (some of its agents may have been handed back, :meth:`_release`)."""
        return (self._everyone and len(self._scripts) > 0) or self.decides_all(env)

    def _release(self, env: Env) -> None:
        """While a plan of everyone runs (of at most :data:`RELEASE_AGENTS` agents, not on a :func:`corridor_map`),
        every :data:`RELEASE_EVERY` steps: hand back to the policy each agent still on its way whose way to its goal
        in the plan, its cell now included, is its own (:meth:`~llmdr.scripts.Scripts.own_paths`: no other script
        holds a cell of it, or with :data:`RELEASE_TRAILING` only before the agent gets there) and that arrives at
        least :data:`RELEASE_SLACK` steps before the plan ends; then note the cells the scripts left hold. Until the next check the agents handed
        back move only to cells outside that set (:meth:`_guarded`): the scripts' cells only ever shrink, and no
        agent handed back stands on one, so no script is ever blocked. An agent on its goal stays planned (the
        policy could step it off, and it decides nothing there)."""
        now = env.step_count
        if not (RELEASE and self._everyone and self._hands_back and len(self._scripts)) or now - self._released_at < RELEASE_EVERY:
            return
        self._released_at = now
        own, last = self._scripts.own_paths(env.flat_positions, RELEASE_TRAILING)
        back = own & (last > 0) & (last + RELEASE_SLACK <= self._scripts.pending())  # on its way, not on its goal
        if back.any():
            ids = self._scripts.agents[back]
            self._handed[ids] = True
            self._due[ids] = now + last[back]
            self._scripts.drop(ids)
        if self._handed.any():
            reserved = np.zeros(env.num_cells, dtype=bool)
            reserved[self._scripts.remaining_cells()] = True
            self._reserved = reserved

    def _refine(self, env: Env) -> bool:
        """While a plan of everyone runs: every :data:`REFINE_EVERY` steps, LaCAM's refined plan from here; when it
        is shorter than the steps the running plan has left (which are more than the longest distance to go), it
        replaces that plan (a ``refine`` note) and the caller starts a resolution with no groups, as for a new plan.
        At once, and whatever its length, when an agent the plan handed back (:meth:`_release`) can no longer
        arrive before the plan ends (a ``late`` note): the plan would end with the team short of its goals."""
        now = env.step_count
        if self._everyone_at is None:
            return False
        if LAG_AGENT_NODES // max(1, int(env.active.sum())) <= GLOBAL_NODES:
            return False  # a team too large for a refined plan (its first plans are not tried again)
        left = self._scripts.pending()
        late = self._late(env, left)
        if not late and (REFINE_EVERY <= 0 or now - self._everyone_at < self._refine_gap):
            return False
        self._everyone_at = now
        if not late and left <= int(env.distances.of(env.positions).max(initial=0)):
            return False  # the plan is already as short as the distances allow
        team, found = self._solve_everyone(env, refine=True)
        notes, self._notes = self._notes, []
        shorter = found.plan is not None and (late or len(found.plan) - 1 < left)
        if not shorter or not self._fix_everyone(env, team, found, "late" if late else "refine", left):
            self._notes = notes
            self._refine_gap *= 2  # no shorter plan here: try again later
            return False
        self._refine_gap = REFINE_EVERY
        self._joint_tries = 0
        self._set_groups(env, [])
        return True

    def _late(self, env: Env, left: int) -> bool:
        """Whether an agent the running plan handed back is farther from its goal than the ``left`` steps of the plan."""
        if not self._any_handed(env):
            return False
        ids = np.flatnonzero(self._handed)
        return bool((env.distances.of(env.positions)[ids] > left).any())

    def _plan_joint(self, env: Env, knot: Sequence[int]) -> bool:
        """Plan ``knot`` with the joint search (others fixed); whether a plan was fixed."""
        self._joint_tries += 1
        plan = joint_plan(env, knot, rng=self._rng)
        cut = plan is not None and env.cuts_plan(np.asarray(knot), np.vstack([env.flat_positions[list(knot)], plan]))
        self._notes.append({"planner": "joint", "agents": list(knot),
                            "status": "no-plan" if plan is None else "cut" if cut else "solved",
                            "steps": 0 if plan is None else len(plan)})
        if plan is None or cut:
            return False
        self._scripts.add(knot, plan)
        return True

    def _plan_lacam(self, env: Env, core: Sequence[int]) -> bool:
        """Plan the knot around ``core`` with LaCAM (others held); whether a plan was fixed.

        A region too tight to untie the knot in (LaCAM proves it ``unsolvable`` there: e.g. a
        one-wide aisle whose agents must pass each other) is tried once more at
        :data:`KNOT_GROWTH` times the radius, path and size.
        """
        for scale in (1, KNOT_GROWTH):
            status = self._lacam_attempt(env, core, scale)
            if status != "unsolvable":
                return status == "solved"
        return False

    def _lacam_attempt(self, env: Env, core: Sequence[int], scale: int) -> str:
        """One LaCAM attempt on the knot around ``core`` with its region scaled by ``scale``; its status."""
        reserved = self._scripts.remaining_cells().tolist()
        knot = make_knot(env, core, KNOT_LIMIT, reserved=reserved, exclude=self._scripts.agents.tolist(), radius=KNOT_RADIUS * scale,
                         path_length=KNOT_PATH * scale, max_cells=KNOT_CELLS * scale)
        if knot is None:
            self._notes.append({"planner": "lacam", "agents": list(core), "status": "no-goals", "steps": 0})
            return "no-goals"
        seed = self.seed * 1_000_003 + env.step_count  # the joint search's random stream stays untouched
        local = lacam_solve(knot.box.table, knot.starts, knot.goals, knot.dist, time_limit=LACAM_SECONDS,
                            node_limit=LACAM_NODES, seed=seed, blocked=knot.blocked.astype(np.int64),  # 0/1 ints
                            rotations=not env.follow_lower_only)  # the knot's problem, on its box's cells
        flat = local if local.plan is None else replace(local, plan=knot.flat(local.plan))
        found = runnable(env, np.asarray(knot.agents), flat)
        steps = 0 if found.plan is None else len(found.plan) - 1
        self._notes.append({"planner": "lacam", "agents": list(knot.agents), "status": found.status,
                            "steps": steps, "region": len(knot.cells), "nodes": found.nodes,
                            "seconds": round(found.seconds, 4)})
        if found.plan is None or steps == 0:
            return found.status if found.plan is None else "no-plan"
        self._scripts.add(knot.agents, found.plan[1:KNOT_STEPS + 1], start=found.plan[0])  # a long plan: its start only
        return "solved"

    def start_notes(self) -> dict[str, Any]:
        """What the last :meth:`start` planned, for the resolution's event.

        Returns:
            ``{}`` when no knot was planned or tried; else ``{"planned_by": [planners whose
            plan runs, in order, no repeats: "joint", "lacam"], "knots": [one dict per try:
            "planner", "agents" (ids), "status" ("solved", "no-plan", "no-goals",
            "unsolvable", "timeout", "cut": found, but the environment's rules would stop it part way
            with the other agents standing still: a joint plan, :meth:`~llmdr.env.Env.cuts_plan`, or a LaCAM plan
            they cannot run even with waits, :meth:`~llmdr.env.Env.schedule`), "steps" (plan length, as the
            rules run it); LaCAM's also "region" (cells), "nodes", "seconds"; a plan of every agent also "trigger": "stall", "lag", "deadline" or
            "refine" (a shorter plan that replaced a running plan of everyone, see :meth:`plan_between`; with
            "replaces": the steps the replaced plan had left) or "late" (the same, because an agent that plan handed
            back could no longer arrive before it ended, :meth:`_refine`)]}``.
        """
        if not self._notes:
            return {}
        used = [n["planner"] for n in self._notes if n["status"] == "solved" and n["steps"] > 0]
        return {"planned_by": list(dict.fromkeys(used)), "knots": [dict(n) for n in self._notes]}

    def pending(self) -> int:
        return self._scripts.pending()

    def decides_all(self, env: Env) -> bool:
        """Every agent on the map has a scripted move left (a plan of everyone runs). Kept for the state and the
        scripts it was answered for (the runner asks before a step, and :meth:`fixed_step` again)."""
        cached = self._decides
        if cached is not None and cached[0] is env.positions and cached[1] == (env.step_count, self._scripts.version):
            return cached[2]
        on = env.active
        answer = len(self._scripts) >= int(on.sum()) and self._scripts.covers(on)
        self._decides = (env.positions, (env.step_count, self._scripts.version), answer)
        return answer

    def roles(self) -> dict[int, Role]:
        return dict(self._roles)

    def _lead_field(self, env: Env, lead: int, group: DeadlockGroup) -> LeadField:
        """The lead's cost-to-go after entering each flat cell: surcharge of the cell plus its
        distance to the goal, with parked agents and group members as surcharges (bounded,
        see :class:`LeadField`)."""
        cur = env.flat_positions
        parked = env.at_goal()
        parked[list(group.agent_ids)] = True
        parked[lead] = False
        return self._field(env, lead, cur[parked])

    def _field(self, env: Env, agent: int, blocked: IntArray) -> LeadField:
        """``agent``'s cost field to its goal from where it stands, ``blocked`` cells at :attr:`block_cost` extra."""
        return LeadField(CellGraph.of(env), int(env.goal_flat[agent]), blocked, self.block_cost, int(env.flat_positions[agent]))

    def _assign_roles(self, env: Env, dist: IntArray | None) -> None:
        """Every agent's role this step: scripted agents ``planned``, agents handed back by a plan of everyone that
        can no longer arrive when the plan had them arrive ``lead`` (along their shortest paths: the plan's slack
        is not theirs to lose), then each group's (``dist``: each agent's distance to its goal, needed with groups
        or agents handed back)."""
        roles: dict[int, Role] = dict.fromkeys(self._scripts.agents.tolist(), Role.PLANNED)
        self._roles = roles
        if self._any_handed(env):
            assert dist is not None, "agents handed back need the distances"
            late = np.flatnonzero(self._handed & (dist > self._due - env.step_count)).tolist()
            roles.update(dict.fromkeys(late, Role.LEAD))
            if self.block_cost > 0:
                for a in late:
                    if a not in self._lead_fields:  # around the cells the scripts hold, at their surcharge
                        self._lead_fields[a] = self._field(env, a, np.flatnonzero(self._reserved))
        if not self._groups:
            return
        assert dist is not None, "groups need the distances"
        for gi, group in enumerate(self._groups):
            if group.strategy is Strategy.RADIATION:
                roles.update({a: Role.RADIATE for a in group.agent_ids})
                continue
            lead = self._leads[gi]
            if lead == DISSOLVED:
                continue
            if lead < 0 or dist[lead] == 0:
                off = [a for a in group.agent_ids if dist[a] > 0]
                if not off:  # every member has arrived: the group is untied, its agents are free again
                    self._leads[gi] = DISSOLVED
                    continue
                lead = max(off, key=lambda a: (int(dist[a]), -a))
                self._leads[gi] = lead
                if self.block_cost > 0:
                    self._lead_fields[lead] = self._lead_field(env, lead, group)
            roles.update({a: (Role.LEAD if a == lead else Role.YIELD) for a in group.agent_ids})

    def _pace(self, dist: IntArray, dist_after: FloatArray, probs: FloatArray, prio: FloatArray) -> None:
        """The makespan-critical agents in no group (off their goals, at the longest distance ``dist``):
        the lead's class in ``prio``, and role ``lead`` for this step where the policy's first choice
        (``probs``) does not shorten the distance (``dist_after``: per action)."""
        longest = int(dist.max(initial=0))
        if longest == 0:
            return
        critical = [a for a in np.nonzero(dist == longest)[0].tolist() if a not in self._roles]
        prio[critical] = CLASS_RANK[Role.LEAD]
        first = np.argmax(probs[critical], axis=1)
        for a, act in zip(critical, first.tolist()):
            if dist_after[a, act] >= dist[a]:
                self._roles[a] = Role.LEAD

    def fixed_step(self, env: Env) -> IntArray | None:
        """A step of a plan of everyone (:meth:`decides_all`) whose scripted cells are conflict-free: the
        cells the PIBT search would return for them, without the search (and without the policy)."""
        self._release(env)
        if not self.decides_all(env):
            return None
        self._assign_roles(env, env.distances.of(env.positions) if self._groups or self._any_handed(env) else None)
        return self._scripted_step(env)

    def step(self, env: Env, probs: FloatArray) -> IntArray:
        self._release(env)
        cur = env.flat_positions
        nxt = action_cells(env.neighbours, cur)
        after = env.distances.at_next(nxt)
        dist = after[:, Action.STAY]  # its distance now
        self._assign_roles(env, dist)
        dist_after = after.astype(np.float64)
        keys = -probs.copy()  # free agents: base policy order
        prio = np.full(env.num_agents, CLASS_RANK[Role.FREE])
        if self.pace:
            self._pace(dist, dist_after, probs, prio)
        if self._roles:
            prio[list(self._roles)] = [CLASS_RANK[role] for role in self._roles.values()]
            yields = [a for a, role in self._roles.items() if role is Role.YIELD]
            keys[yields, Action.STAY] = -2.0  # yield: stay first, then the policy's order
        leads = [a for a, role in self._roles.items() if role is Role.LEAD]
        if leads:
            lead_after = dist_after[leads]  # a lead with no field (block_cost 0, a pace lead): its distances
            fielded = [k for k, a in enumerate(leads) if a in self._lead_fields]
            if fielded:
                ids = [leads[k] for k in fielded]
                lead_after[fielded] = self._lookup.after([self._lead_fields[a] for a in ids], cur[ids].tolist(), nxt[ids])
            keys[leads] = lead_after - 0.5 * probs[leads]
        for gi, group in enumerate(self._groups):
            if group.strategy is Strategy.RADIATION:
                ids = list(group.agent_ids)
                rc = np.stack(np.divmod(nxt[ids], env.width), axis=2).astype(np.float64)  # (k, 5, 2)
                away = np.abs(rc - self._centers[gi]).sum(axis=2)
                keys[ids] = -away + 1e-3 * dist_after[ids]
        scale = 1.0 / (dist.max() + 1.0)  # distance levels are ``scale`` apart; ties get less than half of it
        prio += (dist + 0.5 * self._tie_break(env.num_agents)) * scale
        order = np.argsort(keys, axis=1, kind="stable")
        guarded = self._guarded(env, order, nxt)
        fixed = self._pop_scripts()
        try:
            return on_map_step(env, prio, guarded, fixed)
        except PibtFailure:
            self._scripts.clear()  # someone stands in the way: drop the plan, resolve by priorities
            return on_map_step(env, prio, order, {})

    def _guarded(self, env: Env, order: IntArray, nxt: IntArray) -> IntArray:
        """``order`` with, for each agent a plan of everyone handed back (:meth:`_release`), the actions into a cell
        its scripts hold taken out (the others keep their order; ``stay`` fills the row's end: the cell the agent
        stands on is never one of them)."""
        if not self._any_handed(env):
            return order
        ids = np.flatnonzero(self._handed)
        rows = order[ids]
        into = self._reserved[np.take_along_axis(nxt[ids], rows, axis=1)]
        kept = np.argsort(into, axis=1, kind="stable")  # the other actions first, in their order
        guarded = order.copy()
        guarded[ids] = np.where(np.take_along_axis(into, kept, axis=1), int(Action.STAY), np.take_along_axis(rows, kept, axis=1))
        return guarded

    def _pop_scripts(self) -> dict[int, int]:
        """Each scripted agent's next cell, taken off its script (finished scripts dropped), in script order."""
        agents, cells = self._scripts.pop()
        return dict(zip(agents.tolist(), cells.tolist()))

    def _scripted_step(self, env: Env) -> IntArray | None:
        """The next cells with each scripted agent on its script's next cell (the others stay; the caller
        checks :meth:`decides_all`) when those are legal moves the step rules leave as they are (no vertex or
        swap conflict among the agents on the map): the scripts advance. ``None`` otherwise (scripts untouched)."""
        cur = env.flat_positions
        agents, cells = self._scripts.peek()
        nxt = cur.copy()
        nxt[agents] = cells
        on = env.active
        if not (env.neighbours[cur[agents]] == cells[:, None]).any(axis=1).all():
            return None
        if not np.array_equal(env.settle(cur[on], nxt[on]), nxt[on]):
            return None  # a vertex or swap conflict: the step rules would change the moves
        self._scripts.pop()
        return nxt
