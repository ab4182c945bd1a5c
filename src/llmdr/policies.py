"""Base policies: the ``Policy`` protocol and the built-in shortest-path ``greedy`` policy.

A policy maps the environment to per-agent action probabilities ``(num_agents, 5)`` in
``Action`` order. The base step takes the argmax (as DHC/DCC do at test time). A
recurrent policy keeps its hidden state behind :meth:`Policy.get_state` /
:meth:`Policy.set_state` so that look-ahead can roll it back with the environment.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from llmdr.env import Env
from llmdr.instance import Instance
from llmdr.types import NUM_ACTIONS, FloatArray, IntArray


@runtime_checkable
class Policy(Protocol):
    """A (possibly learned, possibly recurrent) decentralised MAPF policy."""

    name: str

    def reset(self, instance: Instance) -> None:
        """Prepare for a new episode on ``instance``."""

    def action_probs(self, env: Env) -> FloatArray:
        """``(num_agents, 5)`` action probabilities in ``Action`` order for the current state."""
        ...

    def get_state(self) -> Any:
        """Hidden state to store in a snapshot (``None`` for a memoryless policy)."""

    def set_state(self, state: Any) -> None:
        """Restore hidden state taken by :meth:`get_state`."""


def greedy_actions(probs: FloatArray) -> IntArray:
    """``(num_agents,)`` argmax action of ``(num_agents, 5)`` probabilities (lowest index on ties)."""
    return np.asarray(np.argmax(probs, axis=1), dtype=np.int64)


def softmax(logits: FloatArray, axis: int = -1) -> FloatArray:
    """Numerically stable softmax."""
    z = logits - logits.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return np.asarray(e / e.sum(axis=axis, keepdims=True))


class GreedyPolicy:
    """Move along a shortest path to the goal, ignoring other agents.

    Each action is scored by the BFS distance to goal after taking it (a blocked move
    scores as staying). Lower distance is better; ties go to the earlier action in
    ``Action`` order (up, down, left, right, then stay). With ``noise > 0`` each agent,
    with that probability per step, prefers a uniformly random action instead; the
    noise is a pure function of ``(seed, step)``, so look-ahead and replay agree.

    Args:
        noise: probability of a random preferred action per agent and step.
        seed: noise seed.
        temperature: softness of the returned probabilities (argmax is unaffected).
    """

    name = "greedy"

    def __init__(self, noise: float = 0.0, seed: int = 0, temperature: float = 0.5) -> None:
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"noise must be in [0, 1], got {noise}")
        self.noise = noise
        self.seed = seed
        self.temperature = temperature
        # Tie-break: earlier action slightly preferred; STAY last among equals.
        self._tie = np.array([4, 0, 1, 2, 3], dtype=np.float64) * 1e-3

    def reset(self, instance: Instance) -> None:
        """Nothing to prepare: distances come from the environment."""

    def action_probs(self, env: Env) -> FloatArray:
        """``(num_agents, 5)`` softmax of minus distance-after-action (see class docstring)."""
        d = env.distances.after_actions(env.positions, env.neighbours).astype(np.float64)
        d = d - d.min(axis=1, keepdims=True)
        scores = -(d + self._tie) / self.temperature
        if self.noise > 0.0:
            rng = np.random.default_rng((self.seed, env.step_count))
            pick = rng.random(env.num_agents) < self.noise
            choice = rng.integers(0, NUM_ACTIONS, size=env.num_agents)
            scores[pick, choice[pick]] = scores[pick].max(axis=1) + 1.0
        return softmax(scores)

    def get_state(self) -> Any:
        return None

    def set_state(self, state: Any) -> None:
        return None
