"""Base policies: the ``Policy`` protocol and the built-in shortest-path ``greedy`` policy.

A policy maps the environment to per-agent action probabilities ``(num_agents, 5)`` in
``Action`` order. The base step takes the argmax (as DHC/DCC do at test time). A
recurrent policy keeps its hidden state behind :meth:`Policy.get_state` /
:meth:`Policy.set_state` so that look-ahead can roll it back with the environment.

Seeds: a policy that makes random choices may also implement the optional
``reseed(seed: int)`` (:class:`Reseedable`); the runner calls it with the run's seed before
each episode (:func:`apply_seed`). A policy built with an explicit seed (``greedy:seed=3``,
``learned:seed=3``) keeps it: ``reseed`` changes only a seed that was left unset.
The first output of every episode is checked (:func:`check_probs`, :class:`CheckedPolicy`).

Skipped steps: when every agent's next move is already fixed (a plan of every agent runs), the
LLMDR loop does not need the policy's output. A policy may implement the optional
``skip(env) -> bool`` (:class:`Skippable`): keep whatever per-step state its later outputs depend
on, as :meth:`Policy.action_probs` would at this state, and return ``True``; the loop then does not
ask it (:func:`skip_step`). Without the hook, or when it returns ``False``, the policy is asked as usual.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.types import NUM_ACTIONS, FloatArray, IntArray

PROB_TOLERANCE = 1e-4  # how far a row of probabilities may sum from 1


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


@runtime_checkable
class Reseedable(Protocol):
    """The optional seed hook of a policy (see the module docstring)."""

    def reseed(self, seed: int) -> None:
        """Use ``seed`` for the next episode's random choices unless the seed was set explicitly."""


@runtime_checkable
class Skippable(Protocol):
    """The optional skipped-step hook of a policy (see the module docstring)."""

    def skip(self, env: Env) -> bool:
        """Take the current state without giving an output; ``False`` when the policy must be asked instead."""
        ...


def skip_step(policy: Any, env: Env) -> bool:
    """Whether ``policy`` took the current state through its ``skip`` hook (``False`` without one)."""
    hook = getattr(policy, "skip", None)  # not isinstance(policy, Skippable): that check is slow
    return callable(hook) and bool(hook(env))


def apply_seed(obj: Any, seed: int) -> None:
    """Call ``obj.reseed(seed)`` when ``obj`` (a policy, a resolver) has that hook; otherwise do nothing."""
    if isinstance(obj, Reseedable):
        obj.reseed(seed)


def check_probs(probs: Any, num_agents: int, who: str, step: int = 0) -> FloatArray:
    """Raise :class:`PolicyError` unless ``probs`` are valid action probabilities.

    Args:
        probs: a policy's output.
        num_agents: the team size.
        who: the policy's name, for the message.
        step: the step the output was given at.

    Returns:
        ``probs`` as a ``(num_agents, 5)`` float array: finite, non-negative, rows summing to 1
        within :data:`PROB_TOLERANCE`.
    """
    where = f"policy {who!r}: step {step}"
    try:
        arr = np.asarray(probs, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"{where}: output is not a numeric array ({type(probs).__name__}: {exc})") from None
    if arr.shape != (num_agents, NUM_ACTIONS):
        raise PolicyError(f"{where}: output has shape {arr.shape}, expected ({num_agents}, {NUM_ACTIONS})")
    bad = _first_bad_rows(arr)
    if bad is not None:
        raise PolicyError(f"{where}: {bad}")
    return arr


def _first_bad_rows(arr: FloatArray) -> str | None:
    """What is wrong with ``(N, 5)`` probabilities (NaN, negative, unnormalised), or ``None``."""
    checks = (
        (~np.isfinite(arr).all(axis=1), "NaN or infinite probabilities"),
        ((arr < 0).any(axis=1), "negative probabilities"),
        (np.abs(arr.sum(axis=1) - 1.0) > PROB_TOLERANCE, "probabilities that do not sum to 1"),
    )
    for rows, what in checks:
        if rows.any():
            agents = np.nonzero(rows)[0]
            return f"{what} for agents {agents[:8].tolist()} (row {arr[agents[0]].tolist()})"
    return None


class CheckedPolicy:
    """A policy whose first output of each episode is checked with :func:`check_probs`.

    A factory, ``reset`` or first ``action_probs`` that raises becomes a :class:`PolicyError`
    naming the policy. Everything else is passed through unchanged.

    Args:
        policy: the wrapped policy.
    """

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.name = str(getattr(policy, "name", type(policy).__name__))
        self._checked = False

    def reset(self, instance: Instance) -> None:
        self._checked = False
        try:
            self.policy.reset(instance)
        except PolicyError:
            raise
        except Exception as exc:
            raise PolicyError(f"policy {self.name!r}: reset failed: {type(exc).__name__}: {exc}") from exc

    def action_probs(self, env: Env) -> FloatArray:
        if self._checked:
            return self.policy.action_probs(env)
        try:
            probs = self.policy.action_probs(env)
        except PolicyError:
            raise
        except Exception as exc:
            raise PolicyError(f"policy {self.name!r}: step {env.step_count}: {type(exc).__name__}: {exc}") from exc
        out = check_probs(probs, env.num_agents, self.name, env.step_count)
        self._checked = True
        return out

    def get_state(self) -> Any:
        return self.policy.get_state()

    def set_state(self, state: Any) -> None:
        self.policy.set_state(state)

    def skip(self, env: Env) -> bool:
        return self._checked and skip_step(self.policy, env)  # the first output is always checked


def greedy_actions(probs: FloatArray) -> IntArray:
    """``(num_agents,)`` argmax action of ``(num_agents, 5)`` probabilities (lowest index on ties)."""
    return np.asarray(np.argmax(probs, axis=1), dtype=np.int64)


def softmax(logits: FloatArray, axis: int = -1) -> FloatArray:
    """Numerically stable softmax."""
    e = np.exp(logits - logits.max(axis=axis, keepdims=True))
    e /= e.sum(axis=axis, keepdims=True)
    return e


class GreedyPolicy:
    """Move along a shortest path to the goal, ignoring other agents.

    Each action is scored by the BFS distance to goal after taking it (a blocked move
    scores as staying). Lower distance is better; ties go to the earlier action in
    ``Action`` order (up, down, left, right, then stay). With ``noise > 0`` each agent,
    with that probability per step, prefers a uniformly random action instead; the
    noise is a pure function of ``(seed, step)``, so look-ahead and replay agree.

    Args:
        noise: probability of a random preferred action per agent and step.
        seed: noise seed; ``None`` (default) takes the run's seed (see :meth:`reseed`; 0 until then).
        temperature: softness of the returned probabilities (argmax is unaffected).
    """

    name = "greedy"

    def __init__(self, noise: float = 0.0, seed: int | None = None, temperature: float = 0.5) -> None:
        if not 0.0 <= noise <= 1.0:
            raise ValueError(f"noise must be in [0, 1], got {noise}")
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        self.noise = noise
        self.seed = 0 if seed is None else int(seed)
        self.seed_fixed = seed is not None
        self.temperature = temperature
        # Tie-break: earlier action slightly preferred; STAY last among equals.
        self._tie = np.array([4, 0, 1, 2, 3], dtype=np.float64) * 1e-3

    def reseed(self, seed: int) -> None:
        """Take the run's seed, unless one was given to the constructor."""
        if not self.seed_fixed:
            self.seed = int(seed)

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
