"""The base of llmdr's team-network policies, numpy only (torch networks and ONNX models both build on it).

One batched network call per step; the network's recurrent or communication state lives in an
immutable :class:`NetState` behind ``get_state`` / ``set_state``, so that LLMDR's look-ahead rolls
it back together with the environment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.local_policy import ACTION_NAMES, action_permutation, check_output
from llmdr.policies import softmax
from llmdr.types import ACTION_DELTAS, FloatArray, IntArray


@dataclass(frozen=True)
class NetState:
    """What a :class:`NetPolicy` carries between steps (immutable: a snapshot never changes)."""

    step: int
    positions: IntArray  # (N, 2) where the agents were when ``probs`` was given
    memory: Any  # the network's recurrent / communication state (tensors never modified in place)
    probs: FloatArray | None  # (N, 5) the answer given at ``step``


class NetPolicy:
    """Base of the team networks PRIMAL, SACHA and EPH: one batched network call per step.

    A subclass implements :meth:`prepare` (per-episode maps), :meth:`initial_memory` and
    :meth:`decide` (scores in the network's action order and the next memory); this class
    maps the order to ``Action``'s, caches the answer of a step (a repeated call returns it)
    and keeps the memory behind ``get_state`` / ``set_state`` so that the LLMDR look-ahead
    rolls it back with the environment.

    Args:
        name: the policy's name.
        action_order: the network's action names, e.g. ``("up", "down", "left", "right", "stay")``.
    """

    def __init__(self, name: str, action_order: tuple[str, ...]) -> None:
        self.name = name
        self.action_order = action_order
        self.perm = action_permutation(action_order)
        self.to_net = np.array([list(action_order).index(a) for a in ACTION_NAMES], dtype=np.int64)  # ours -> theirs
        self.state: NetState | None = None

    def prepare(self, instance: Instance) -> None:
        """Per-episode precomputation (observation maps); called by :meth:`reset`."""

    def initial_memory(self, instance: Instance) -> Any:
        """The memory before the first step."""
        return None

    def decide(self, env: Env, memory: Any, previous: IntArray) -> tuple[np.ndarray, Any]:
        """One network step.

        Args:
            env: the current state.
            memory: the memory after the previous step.
            previous: ``(N,)`` each agent's previous action in the network's order (the move
                actually made, else the action chosen; -1 before the first step).

        Returns:
            ``(N, 5)`` scores (logits / Q-values) in the network's order and the next memory.
        """
        raise NotImplementedError

    def to_probs(self, scores: FloatArray, env: Env, memory: Any) -> FloatArray:
        """``(N, 5)`` probabilities in ``Action`` order from scores already in that order (softmax).

        ``memory`` is what :meth:`decide` returned for this step.
        """
        return softmax(scores)

    def reset(self, instance: Instance) -> None:
        self.prepare(instance)
        self.state = NetState(-1, np.array(instance.starts), self.initial_memory(instance), None)

    def previous_actions(self, env: Env) -> IntArray:
        """``(N,)`` previous action in the network's order: the move made, else the action chosen, -1 at first."""
        assert self.state is not None
        last = np.full(env.num_agents, -1, np.int64)
        if self.state.probs is not None:
            last = self.to_net[np.argmax(self.state.probs, axis=1)]
        delta = env.positions - self.state.positions
        moved = np.abs(delta).sum(axis=1) == 1
        if moved.any():
            ours = np.argmax((ACTION_DELTAS[None, :, :] == delta[moved, None, :]).all(axis=2), axis=1)
            last[moved] = self.to_net[ours]
        return last

    def action_probs(self, env: Env) -> FloatArray:
        state = self.state
        if state is None:
            raise PolicyError(f"{self.name}: action_probs called before reset")
        if state.step == env.step_count and state.probs is not None and np.array_equal(state.positions, env.positions):
            return state.probs
        scores, memory = self.decide(env, state.memory, self.previous_actions(env))
        raw = check_output(np.asarray(scores), env.num_agents, env.step_count, self.name)
        probs = self.to_probs(raw[:, self.perm].astype(np.float64), env, memory)
        self.state = NetState(env.step_count, env.positions.copy(), memory, probs)
        return probs

    def get_state(self) -> Any:
        return self.state

    def set_state(self, state: Any) -> None:
        self.state = state


def one_hot(previous: IntArray) -> np.ndarray:
    """``(N, 5)`` float32 one-hot of previous actions in the network's order (``-1`` -> zeros)."""
    out = np.zeros((len(previous), 5), dtype=np.float32)
    known = previous >= 0
    out[np.nonzero(known)[0], previous[known]] = 1.0
    return out
