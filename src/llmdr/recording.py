"""Recording an episode: positions per step, resolution events and summed detector facts.

A :class:`Recorder` wraps the step loop of every method: a method hands it each new
state (or a stretch of plan it executed) and each resolution; nothing is copied beyond
one ``(num_agents, 2)`` array per step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from llmdr.events import Event
from llmdr.types import IntArray


class Recorder:
    """What an episode did, step by step.

    Attributes:
        frames: ``(num_agents, 2)`` positions at steps ``0..T``.
        events: the resolutions, in order.
        stats: numeric ``Detection.info`` entries summed over the episode.
        loops: detection loops run.
    """

    def __init__(self, start: IntArray) -> None:
        self.frames: list[IntArray] = [np.array(start, copy=True)]
        self.events: list[Event] = []
        self.stats: dict[str, float] = {}
        self.loops = 0

    def add(self, positions: IntArray) -> None:
        """Record the positions after one executed step."""
        self.frames.append(positions.copy())

    def extend(self, frames: IntArray) -> None:
        """Record ``(k, num_agents, 2)`` positions after ``k`` executed steps."""
        self.frames.extend(np.asarray(frames))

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
