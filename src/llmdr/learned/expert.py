"""The imitation experts: one PIBT step with shortest-path preferences and dynamic priorities
(:class:`PibtExpert`, the default; ``pibt-random`` draws its ties between equally short moves at
random), or the next step of a LaCAM* plan (:class:`LacamExpert`).

:class:`StepPriorities` tracks PIBT's dynamic priorities along a trajectory (one update
per environment step, idempotent within a step), so the learned policy that observes
them and the expert that labels with them agree on every state, including states the
learner reached on its own (DAgger).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from llmdr.env import Env
from llmdr.lacam import solve as lacam_solve
from llmdr.pibt import PibtPriorities, order_by_distance, pibt_step
from llmdr.types import BoolArray, FloatArray, IntArray


@dataclass(frozen=True)
class PriorityState:
    """A snapshot of :class:`StepPriorities`: the step of the last update and ``(num_agents,)`` values."""

    step: int
    values: FloatArray


class StepPriorities:
    """PIBT's dynamic priorities, advanced once per environment step.

    Args:
        num_agents: team size.
        seed: seed of the per-agent tie-break offsets (as :class:`llmdr.pibt.PibtPriorities`).
    """

    def __init__(self, num_agents: int, seed: int = 0) -> None:
        self._prio = PibtPriorities(num_agents, seed)
        self._step = -1

    def at(self, env: Env) -> FloatArray:
        """``(num_agents,)`` priorities for the environment's current step."""
        if env.step_count != self._step:
            self._prio.update(env.at_goal())
            self._step = env.step_count
        return self._prio.values

    def get_state(self) -> PriorityState:
        return PriorityState(self._step, self._prio.values.copy())

    def set_state(self, state: PriorityState) -> None:
        self._step = state.step
        self._prio.values = state.values.copy()


def moves_to_actions(neighbours: IntArray, current: IntArray, nxt: IntArray) -> IntArray:
    """``(num_agents,)`` ``Action`` leading from flat cells ``current`` to adjacent flat cells ``nxt``."""
    return np.asarray(np.argmax(neighbours[current] == nxt[:, None], axis=1), dtype=np.int64)


class Expert(Protocol):
    """What rollouts need of an expert: start an episode, then label each state with collision-free next cells."""

    name: str

    def reset(self, env: Env) -> None: ...

    def next_cells(self, env: Env) -> IntArray: ...


FREE_FIRST = 0.25  # added to the distance after a move into a cell another agent stands on (below one step)


def occupied_moves(env: Env) -> BoolArray:
    """``(num_agents, 5)``: whether each move (not ``stay``) leads into a cell an agent stands on now."""
    occupied = np.zeros(env.neighbours.shape[0] + 1, dtype=bool)  # the last entry: -1, a blocked move
    occupied[env.flat_positions] = True
    taken = occupied[env.neighbours[env.flat_positions]]
    taken[:, 0] = False
    return taken


class PibtExpert:
    """Labels a state with PIBT's next move for every agent.

    With ``random_ties=0`` ties between equally short moves are broken in ``Action`` order, so the
    same state always gets the same label. Such a PIBT is a weak solver on maps with rooms and doors:
    its agents take the same side of every detour at every step and circle (run as a policy on the
    first 32 instances of ``paper100/den312d_64agents`` it solves 41 %, the same PIBT with random ties
    97 %), while on the warehouse its fixed order keeps agents in lanes (with LLMDR, ties always
    random cost 3.5 steps of EL there). With ``random_ties=q`` each agent's ties at a step are drawn
    at random with probability ``q`` (a pure function of ``(seed, the episode's starts, step)``), else
    taken in ``Action`` order: a learner's labels on tied moves then split ``1 - q/2 : q/2`` (for
    two tied moves), it learns the split, and its sampling reproduces it.

    With ``free_first`` (``pibt-free``), of equally short moves those into a cell no agent stands on come
    first (then the ties as above): an agent whose first choice is taken goes the other equally short way
    instead of pushing or waiting, a rule a learner can see in its window.

    Args:
        seed: seed of the priorities' tie-break offsets (and of the random ties).
        random_ties: probability in ``[0, 1]`` that an agent's ties at a step are drawn at random.
        free_first: order equally short moves into free cells before those into occupied ones.
    """

    name = "pibt-expert"

    def __init__(self, seed: int = 0, random_ties: float = 0.0, free_first: bool = False) -> None:
        if not 0.0 <= random_ties <= 1.0:
            raise ValueError(f"random_ties must be in [0, 1], got {random_ties}")
        self.seed = seed
        self.random_ties = float(random_ties)
        self.free_first = free_first
        self.priorities: StepPriorities | None = None
        self._episode = 0

    def reset(self, env: Env) -> None:
        """Start tracking priorities for a new episode."""
        self.priorities = StepPriorities(env.num_agents, self.seed)
        self._episode = zlib.crc32(np.ascontiguousarray(env.flat_positions, dtype=np.int64).tobytes())

    def next_cells(self, env: Env) -> IntArray:
        """``(num_agents,)`` collision-free flat next cells of the expert."""
        if self.priorities is None:
            raise RuntimeError("PibtExpert.next_cells called before reset")
        prio = self.priorities.at(env)
        dist = env.distances.after_actions(env.positions, env.neighbours)
        if self.free_first:  # of equally short moves, those to a cell no agent stands on come first
            dist = dist + FREE_FIRST * occupied_moves(env)
        ties = np.random.default_rng((self.seed, self._episode, env.step_count)) if self.random_ties > 0 else None
        order = order_by_distance(dist, ties, self.random_ties)
        return pibt_step(env.neighbours, env.flat_positions, prio, order)

    def actions(self, env: Env) -> IntArray:
        """``(num_agents,)`` expert actions (they never conflict under the step rules)."""
        return moves_to_actions(env.neighbours, env.flat_positions, self.next_cells(env))


class LacamExpert:
    """Labels a state with the next step of a LaCAM plan from it (makespan near the lower bound).

    The episode's start is planned with LaCAM* (``refine`` seconds after the first solution);
    while the episode follows the plan, each label is the plan's next configuration. A state
    off the plan (the learner moved, in DAgger) is planned again from there (first solution
    only: ``replan_refine`` seconds). Where LaCAM finds no plan in its budget, the state is
    labelled by :class:`PibtExpert`.

    Args:
        seed: seed of LaCAM's tie breaks and of the PIBT fallback.
        refine: seconds of LaCAM* refinement of the episode's first plan.
        replan_refine: the same for plans from states off the plan.
        time_limit: seconds for each first solution.
    """

    name = "lacam-expert"

    def __init__(self, seed: int = 0, refine: float = 0.2, replan_refine: float = 0.0, time_limit: float = 1.0) -> None:
        self.seed, self.refine, self.replan_refine, self.time_limit = seed, refine, replan_refine, time_limit
        self.fallback = PibtExpert(seed)
        self.plan: IntArray | None = None
        self.index = 0
        self.replans = 0

    def reset(self, env: Env) -> None:
        """Plan the new episode from its start."""
        self.fallback.reset(env)
        self.replans = 0
        self._replan(env, self.refine)

    def _replan(self, env: Env, refine: float) -> None:
        found = lacam_solve(env.neighbours, env.flat_positions, env.goal_flat, env.distances.rows(),
                            time_limit=self.time_limit, seed=self.seed + env.step_count, refine=refine)
        self.plan, self.index = found.plan, 0

    def next_cells(self, env: Env) -> IntArray:
        """``(num_agents,)`` collision-free flat next cells of the expert."""
        prio_next = self.fallback.next_cells(env)  # keeps the fallback's priorities in step
        cur = env.flat_positions
        on_plan = self.plan is not None and self.index < len(self.plan) and np.array_equal(self.plan[self.index], cur)
        if not on_plan:
            self.replans += 1
            self._replan(env, self.replan_refine)
        if self.plan is None:
            return prio_next
        if self.index + 1 >= len(self.plan):
            return cur.copy()
        self.index += 1
        return np.asarray(self.plan[self.index], dtype=np.int64)

    def actions(self, env: Env) -> IntArray:
        """``(num_agents,)`` expert actions (they never conflict under the step rules)."""
        return moves_to_actions(env.neighbours, env.flat_positions, self.next_cells(env))


EXPERTS = ("pibt", "pibt-free", "pibt-random", "lacam")
"""Expert names; ``pibt-random:Q`` is ``pibt-random`` with each agent's ties drawn at random with probability ``Q``."""


def pibt_options(name: str) -> dict[str, Any] | None:
    """The :class:`PibtExpert` options (``random_ties``, ``free_first``) of a PIBT expert's name (``pibt``,
    ``pibt-free``, ``pibt-random``, ``pibt-random:Q``); ``None`` for another name.

    Raises:
        ValueError: on ``pibt-random:Q`` with ``Q`` not a number in ``[0, 1]``.
    """
    if name in ("pibt", "pibt-free"):
        return {"random_ties": 0.0, "free_first": name == "pibt-free"}
    base, sep, arg = name.partition(":")
    if base != "pibt-random":
        return None
    try:
        q = float(arg) if sep else 1.0
    except ValueError:
        q = -1.0
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"pibt-random:Q needs a probability Q in [0, 1], got {arg!r}")
    return {"random_ties": q, "free_first": False}


def check_expert(name: str) -> None:
    """Raise ``ValueError`` unless ``name`` is one of :data:`EXPERTS` (or ``pibt-random:Q``)."""
    if name != "lacam" and pibt_options(name) is None:
        raise ValueError(f"expert must be one of {EXPERTS} (or pibt-random:Q), got {name!r}")


def make_expert(name: str, seed: int = 0) -> Expert:
    """The expert called ``name`` (see :func:`check_expert`)."""
    check_expert(name)
    options = pibt_options(name)
    if options is not None:
        return PibtExpert(seed, **options)
    return LacamExpert(seed)
