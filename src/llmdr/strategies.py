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
  base policy (PIBT may still push them out of a lead's way).

Within a class, agents farther from their goals plan first (ties: lower id).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from llmdr.detection import DeadlockGroup
from llmdr.distances import weighted_distance_field
from llmdr.env import Env
from llmdr.pibt import pibt_step
from llmdr.types import Action, FloatArray, IntArray, Role, Solution

CLASS_RANK = {Role.LEAD: 3.0, Role.RADIATE: 2.0, Role.FREE: 1.0, Role.YIELD: 0.0}


@runtime_checkable
class Resolver(Protocol):
    """Turns deadlock groups into collision-free joint moves, one step at a time."""

    name: str

    def start(self, env: Env, groups: Sequence[DeadlockGroup]) -> None:
        """Begin resolving ``groups`` from the environment's current state."""

    def step(self, env: Env, probs: FloatArray) -> IntArray:
        """``(num_agents,)`` flat next cells given the base policy's ``(num_agents, 5)`` probabilities."""
        ...

    def _escalate(self, group: DeadlockGroup) -> DeadlockGroup:
        """A radiation group with a member radiated in the previous resolution gets ``leader``."""
        if self.escalate and group.solution is Solution.RADIATION and self._radiated.intersection(group.agent_ids):
            return DeadlockGroup(group.agent_ids, Solution.LEADER)
        return group

    def roles(self) -> dict[int, Role]:
        """The current role of every agent in a group (agents not listed are free)."""
        ...


class StrategizedPibt:
    """The paper's resolver: roles set agent priorities and action orders; PIBT makes them safe."""

    name = "strategized-pibt"

    def __init__(self, block_cost: float = 10.0, escalate: bool = True) -> None:
        self.block_cost = block_cost
        self.escalate = escalate
        self._radiated: set[int] = set()
        self._lead_fields: dict[int, FloatArray] = {}
        self._groups: list[DeadlockGroup] = []
        self._centers: list[FloatArray] = []
        self._leads: list[int] = []
        self._roles: dict[int, Role] = {}

    def start(self, env: Env, groups: Sequence[DeadlockGroup]) -> None:
        self._groups = [self._escalate(g) for g in groups]
        self._radiated = {a for g in self._groups if g.solution is Solution.RADIATION for a in g.agent_ids}
        self._centers = [env.positions[list(g.agent_ids)].mean(axis=0) for g in self._groups]
        self._leads = [-1] * len(self._groups)
        self._roles = {}
        self._lead_fields = {}

    def _escalate(self, group: DeadlockGroup) -> DeadlockGroup:
        """A radiation group with a member radiated in the previous resolution gets ``leader``."""
        if self.escalate and group.solution is Solution.RADIATION and self._radiated.intersection(group.agent_ids):
            return DeadlockGroup(group.agent_ids, Solution.LEADER)
        return group

    def roles(self) -> dict[int, Role]:
        return dict(self._roles)

    def _lead_field(self, env: Env, lead: int, group: DeadlockGroup) -> FloatArray:
        """The lead's cost-to-go after entering each flat cell: surcharge of the cell plus its
        distance to the goal, with parked agents and group members as surcharges."""
        extra = np.zeros(env.num_cells)
        cur = env.flat_positions
        parked = env.at_goal()
        parked[list(group.agent_ids)] = True
        parked[lead] = False
        extra[cur[parked]] = self.block_cost
        return weighted_distance_field(env.neighbours, int(env.goal_flat[lead]), extra) + extra

    def _assign_roles(self, env: Env, dist: IntArray) -> None:
        roles: dict[int, Role] = {}
        for gi, group in enumerate(self._groups):
            if group.solution is Solution.RADIATION:
                roles.update({a: Role.RADIATE for a in group.agent_ids})
                continue
            lead = self._leads[gi]
            if lead < 0 or dist[lead] == 0:
                off = [a for a in group.agent_ids if dist[a] > 0]
                lead = max(off, key=lambda a: (int(dist[a]), -a)) if off else -1
                self._leads[gi] = lead
                if lead >= 0 and self.block_cost > 0:
                    self._lead_fields[lead] = self._lead_field(env, lead, group)
            roles.update({a: (Role.LEAD if a == lead else Role.YIELD) for a in group.agent_ids})
        self._roles = roles

    def step(self, env: Env, probs: FloatArray) -> IntArray:
        cur = env.flat_positions
        dist = env.distances.of(env.positions)
        self._assign_roles(env, dist)
        dist_after = env.distances.after_actions(env.positions, env.neighbours).astype(np.float64)
        keys = -probs.copy()  # free agents: base policy order
        prio = np.full(env.num_agents, CLASS_RANK[Role.FREE])
        nxt = env.neighbours[cur]
        nxt = np.where(nxt < 0, cur[:, None], nxt)
        rc = np.stack(np.divmod(nxt, env.width), axis=2).astype(np.float64)  # (N, 5, 2)
        for agent, role in self._roles.items():
            prio[agent] = CLASS_RANK[role]
            if role is Role.LEAD:
                field = self._lead_fields.get(agent)
                lead_after = field[nxt[agent]] if field is not None else dist_after[agent]
                keys[agent] = lead_after - 0.5 * probs[agent]
            elif role is Role.YIELD:
                keys[agent] = -probs[agent]
                keys[agent, Action.STAY] = -2.0
        for gi, group in enumerate(self._groups):
            if group.solution is Solution.RADIATION:
                ids = list(group.agent_ids)
                away = np.abs(rc[ids] - self._centers[gi]).sum(axis=2)
                keys[ids] = -away + 1e-3 * dist_after[ids]
        prio += dist / (dist.max() + 1.0)
        order = np.argsort(keys, axis=1, kind="stable")
        return pibt_step(env.neighbours, cur, prio, order)
