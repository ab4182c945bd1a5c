"""Fewer calls: ask the model only about windows where the rule engine sees trouble.

The ``rules`` gate skips a window unless at least one agent is stalled or wandering by
:func:`~llmdr.detection.deadlocked_mask`, and sends only those agents and the agents
within Manhattan distance 2 of one of them at some step of the window. Since the rule
engine's groups never reach farther, its answer on the smaller window is the same.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from llmdr.detection import GROUP_DISTANCE, DetectionWindow, deadlocked_mask


@runtime_checkable
class Gate(Protocol):
    """Chooses what part of a window the model is asked about (an empty window: no call)."""

    name: str

    def select(self, window: DetectionWindow) -> DetectionWindow:
        """The sub-window to send; zero candidates means the window needs no call."""
        ...


class OpenGate:
    """No gate: every window goes to the model whole."""

    name = "none"

    def select(self, window: DetectionWindow) -> DetectionWindow:
        return window


class RuleGate:
    """The rule engine's suspects and their neighbours; nothing when there is no suspect."""

    name = "rules"

    def select(self, window: DetectionWindow) -> DetectionWindow:
        suspects = deadlocked_mask(window)  # (K,)
        if not suspects.any():
            return window.subset([])
        pos = window.positions  # (K, T, 2)
        gap = np.abs(pos[:, None, :, :] - pos[None, suspects, :, :]).sum(axis=3).min(axis=2)  # (K, n_suspects)
        keep = suspects | (gap <= GROUP_DISTANCE).any(axis=1)
        return window.subset(window.agent_ids[keep].tolist())


GATES: dict[str, type[OpenGate] | type[RuleGate]] = {"none": OpenGate, "rules": RuleGate}


def make_gate(name: str) -> Gate:
    """The gate called ``name`` (``none`` or ``rules``)."""
    if name not in GATES:
        raise ValueError(f"unknown gate {name!r}; known: {', '.join(sorted(GATES))}")
    return GATES[name]()
