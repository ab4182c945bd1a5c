"""What one prompt covers: the whole window (``fleet``, the paper) or one deadlock neighbourhood.

The paper's prompt lists every candidate agent, so its size grows with the fleet. In
``neighbourhood`` scope a window is split into the rule engine's suspects
(:func:`~llmdr.detection.deadlocked_mask`: stalled or wandering) clustered with their
context, and each cluster is asked about in a prompt of its own:

* the *context* of a suspect: every agent within Manhattan distance
  :data:`~llmdr.detection.GROUP_DISTANCE` of it at some step of the window (the agents the
  prompt's grouping rule can join to it; the same agents :class:`~llmdr.llm.gate.RuleGate` keeps);
* two suspects whose closest approach during the window is at most :data:`LINK_DISTANCE`
  (``2 * GROUP_DISTANCE``: their contexts touch) are in one neighbourhood, and so are two
  suspects that share a context agent;
* a neighbourhood is a connected component of that graph: neighbourhoods are disjoint, and
  none holds an agent farther than ``GROUP_DISTANCE`` from all of its suspects.

Since the rule engine never groups agents farther apart than ``GROUP_DISTANCE``, its answer
on each neighbourhood is its answer on the whole window restricted to it; a window without
a suspect has no neighbourhood (no call). Neighbourhoods come sorted by their smallest agent id.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from llmdr.detection import GROUP_DISTANCE, DetectionWindow, deadlocked_mask
from llmdr.types import BoolArray, IntArray

LINK_DISTANCE = 2 * GROUP_DISTANCE


@runtime_checkable
class Scope(Protocol):
    """Splits what the gate sends into the windows asked about, one prompt each."""

    name: str

    def split(self, window: DetectionWindow) -> tuple[DetectionWindow, ...]:
        """The windows to ask about, disjoint, in a fixed order; none: no call."""
        ...


class FleetScope:
    """The paper's scope: one prompt with every agent the gate sends."""

    name = "fleet"

    def split(self, window: DetectionWindow) -> tuple[DetectionWindow, ...]:
        return (window,) if window.num_candidates else ()


class NeighbourhoodScope:
    """One prompt per deadlock neighbourhood (see the module docstring)."""

    name = "neighbourhood"

    def split(self, window: DetectionWindow) -> tuple[DetectionWindow, ...]:
        return tuple(window.subset(ids) for ids in neighbourhoods(window))


def closest_approach(positions: IntArray, suspects: IntArray) -> IntArray:
    """``(K, S)``: each agent's smallest Manhattan distance to each suspect at the same step.

    Args:
        positions: ``(K, T, 2)`` cells of the window's agents.
        suspects: ``(S,)`` window indices of the suspects.
    """
    gap = np.full((positions.shape[0], suspects.shape[0]), np.iinfo(np.int64).max, dtype=np.int64)
    for t in range(positions.shape[1]):  # one step at a time: (K, S) memory, not (K, S, T)
        here = positions[:, t, :]  # (K, 2)
        np.minimum(gap, np.abs(here[:, None, :] - here[None, suspects, :]).sum(axis=2), out=gap)
    return gap


def _components(num_nodes: int, edges: IntArray) -> IntArray:
    """``(num_nodes,)`` the smallest node of each node's connected component (``edges``: ``(E, 2)``)."""
    root = np.arange(num_nodes)

    def find(i: int) -> int:
        while root[i] != i:
            root[i] = root[root[i]]
            i = int(root[i])
        return i

    for a, b in edges.tolist():
        ra, rb = find(a), find(b)
        if ra != rb:
            root[max(ra, rb)] = min(ra, rb)
    return np.array([find(i) for i in range(num_nodes)], dtype=np.int64)


def neighbourhoods(window: DetectionWindow, link_distance: int = LINK_DISTANCE) -> list[list[int]]:
    """The window's deadlock neighbourhoods as agent ids, each ascending, sorted by their first id.

    Args:
        window: the detection window.
        link_distance: suspects this close at some step share a neighbourhood.

    Returns:
        Disjoint lists of agent ids; empty when no agent is a suspect.
    """
    stuck: BoolArray = deadlocked_mask(window)  # (K,)
    suspects = np.nonzero(stuck)[0]  # (S,)
    if suspects.size == 0:
        return []
    gap = closest_approach(window.positions, suspects)  # (K, S)
    context = np.argwhere(gap <= GROUP_DISTANCE)  # (E1, 2): agent index, suspect number
    linked = np.argwhere(gap[suspects] <= link_distance)  # (E2, 2): suspect number, suspect number
    edges = np.concatenate([
        np.stack([context[:, 0], suspects[context[:, 1]]], axis=1),
        suspects[linked].reshape(-1, 2),
    ])
    member = np.zeros(window.num_candidates, dtype=bool)
    member[context[:, 0]] = True  # every suspect is in its own context (distance 0)
    root = _components(window.num_candidates, edges)
    ids = window.agent_ids
    groups = [ids[member & (root == r)].tolist() for r in np.unique(root[member])]
    return sorted(groups, key=lambda g: g[0])


SCOPES: dict[str, type[FleetScope] | type[NeighbourhoodScope]] = {"fleet": FleetScope, "neighbourhood": NeighbourhoodScope}


def make_scope(name: str) -> Scope:
    """The scope called ``name`` (``fleet`` or ``neighbourhood``)."""
    if name not in SCOPES:
        raise ValueError(f"unknown scope {name!r}; known: {', '.join(sorted(SCOPES))}")
    return SCOPES[name]()
