"""Recording an episode: positions per step, resolution events and summed detector facts.

A :class:`Recorder` wraps the step loop of every method: a method hands it each new
state (or a stretch of plan it executed) and each resolution; nothing is copied beyond
one ``(num_agents, 2)`` array per step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from llmdr.events import Event
from llmdr.types import DECIDER_CODE, DECIDERS, IntArray


class Recorder:
    """What an episode did, step by step.

    Attributes:
        frames: ``(num_agents, 2)`` positions at steps ``0..T``.
        deciders: ``(num_agents,)`` codes (:data:`~llmdr.types.DECIDERS`) of who decided each
            agent's move, per step ``1..T``.
        events: the resolutions, in order.
        stats: numeric ``Detection.info`` entries summed over the episode.
        loops: detection loops run.
        notes: facts a method hands to ``result.extra`` (e.g. ``{"lacam": {...}}``).
    """

    def __init__(self, start: IntArray) -> None:
        self.frames: list[IntArray] = [np.array(start, copy=True)]
        self.deciders: list[npt.NDArray[np.int8]] = []
        self.events: list[Event] = []
        self.stats: dict[str, float] = {}
        self.loops = 0
        self.notes: dict[str, Any] = {}

    def add(self, positions: IntArray, deciders: npt.NDArray[np.int8] | str = "policy") -> None:
        """Record the positions after one executed step, and who decided each agent's move
        (one name for everyone, or ``(num_agents,)`` codes)."""
        self.frames.append(positions.copy())
        self.deciders.append(_codes(deciders, len(positions)))

    def extend(self, frames: IntArray, decider: str = "policy") -> None:
        """Record ``(k, num_agents, 2)`` positions after ``k`` executed steps, all decided by ``decider``."""
        frames = np.asarray(frames)
        self.frames.extend(frames)
        self.deciders.extend(_codes(decider, frames.shape[1]) for _ in range(len(frames)))

    def decider_codes(self) -> npt.NDArray[np.int8]:
        """``(num_agents, T)`` decider codes of steps ``1..T``."""
        if not self.deciders:
            return np.zeros((len(self.frames[0]), 0), dtype=np.int8)
        return np.stack(self.deciders, axis=1)

    def note(self, key: str, value: Any) -> None:
        """Hand ``value`` to the episode's ``result.extra[key]`` (JSON-serialisable values only)."""
        self.notes[key] = value

    def event(self, event: Event) -> None:
        """Record a finished resolution."""
        self.events.append(event)

    def detection(self, info: Mapping[str, Any]) -> None:
        """Count one detection loop and sum its numeric facts into :attr:`stats`."""
        self.loops += 1
        for key, value in info.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                self.stats[key] = self.stats.get(key, 0) + value

    def paths(self) -> IntArray:
        """``(num_agents, T + 1, 2)``."""
        return np.stack(self.frames, axis=1)


def decision_counts(paths: IntArray, deciders: npt.NDArray[np.int8], goals: IntArray) -> dict[str, int]:
    """Agent-steps per decider, counting only agents off their goal before the step (an agent
    parked on its goal decides nothing).

    Args:
        paths: ``(num_agents, T + 1, 2)``; deciders: ``(num_agents, T)`` codes; goals: ``(num_agents, 2)``.
    """
    active = (paths[:, :-1] != goals[:, None, :]).any(axis=2)  # (N, T)
    counts = np.bincount(deciders[active], minlength=len(DECIDERS))
    return {name: int(n) for name, n in zip(DECIDERS, counts)}


def _codes(deciders: npt.NDArray[np.int8] | str, num_agents: int) -> npt.NDArray[np.int8]:
    if isinstance(deciders, str):
        return np.full(num_agents, DECIDER_CODE[deciders], dtype=np.int8)
    return np.asarray(deciders, dtype=np.int8)
