"""The imitation expert: one PIBT step with shortest-path preferences and dynamic priorities.

:class:`StepPriorities` tracks PIBT's dynamic priorities along a trajectory (one update
per environment step, idempotent within a step), so the learned policy that observes
them and the expert that labels with them agree on every state, including states the
learner reached on its own (DAgger).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llmdr.env import Env
from llmdr.pibt import PibtPriorities, order_by_distance, pibt_step
from llmdr.types import FloatArray, IntArray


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


class PibtExpert:
    """Labels a state with PIBT's next move for every agent.

    Ties between equally short moves are broken in ``Action`` order, so the same state
    always gets the same label.

    Args:
        seed: seed of the priorities' tie-break offsets.
    """

    name = "pibt-expert"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed
        self.priorities: StepPriorities | None = None

    def reset(self, env: Env) -> None:
        """Start tracking priorities for a new episode."""
        self.priorities = StepPriorities(env.num_agents, self.seed)

    def next_cells(self, env: Env) -> IntArray:
        """``(num_agents,)`` collision-free flat next cells of the expert."""
        if self.priorities is None:
            raise RuntimeError("PibtExpert.next_cells called before reset")
        prio = self.priorities.at(env)
        order = order_by_distance(env.distances.after_actions(env.positions, env.neighbours))
        return pibt_step(env.neighbours, env.flat_positions, prio, order)

    def actions(self, env: Env) -> IntArray:
        """``(num_agents,)`` expert actions (they never conflict under the step rules)."""
        return moves_to_actions(env.neighbours, env.flat_positions, self.next_cells(env))
