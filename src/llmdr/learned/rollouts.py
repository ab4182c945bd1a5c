"""Expert and DAgger rollouts: the states a policy visits, labelled with the expert's moves.

Each step records every agent's observation and the :class:`~llmdr.learned.expert.PibtExpert`
action. With probability ``beta`` the expert's joint move is executed, otherwise the
learner's argmax actions (DAgger's mixture policy); ``beta = 1`` is plain behaviour cloning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from llmdr.env import Env
from llmdr.instance import Instance
from llmdr.learned.expert import Expert, PibtExpert
from llmdr.learned.local_policy import LocalPolicy
from llmdr.observations import ObservationSpec
from llmdr.policies import greedy_actions
from llmdr.types import IntArray

Int8Array = npt.NDArray[np.int8]


@dataclass
class Samples:
    """Labelled observations.

    Attributes:
        obs: ``(M, C, S, S)`` int8, the observation times ``2 * radius`` (exact: every
            channel is a multiple of ``1 / (2 * radius)``).
        labels: ``(M,)`` expert ``Action`` per sample.
    """

    obs: Int8Array
    labels: IntArray

    def __len__(self) -> int:
        return len(self.labels)

    @staticmethod
    def concat(parts: list[Samples], spec: ObservationSpec) -> Samples:
        if not parts:
            return Samples(np.zeros((0, *spec.shape), np.int8), np.zeros(0, np.int64))
        return Samples(np.concatenate([p.obs for p in parts]), np.concatenate([p.labels for p in parts]))


def quantise(obs: np.ndarray, spec: ObservationSpec) -> Int8Array:
    """Float observations -> int8 storage (see :class:`Samples`)."""
    return np.rint(obs * (2 * spec.radius)).astype(np.int8)


def dequantise(obs: np.ndarray, spec: ObservationSpec) -> np.ndarray:
    """int8 storage -> float32 observations."""
    return obs.astype(np.float32) / np.float32(2 * spec.radius)


@dataclass(frozen=True)
class RolloutConfig:
    """How one episode is sampled.

    Attributes:
        beta: probability per step of executing the expert's move instead of the learner's.
        sample_rate: fraction of the non-trivial (agent, step) samples kept.
        trivial_rate: fraction kept of samples where the agent is on its goal, alone in
            its window, and the expert stays.
        stall_limit: end the episode after this many steps in which no agent moved.
    """

    beta: float = 1.0
    sample_rate: float = 0.35
    trivial_rate: float = 0.03
    stall_limit: int = 8


def _keep_mask(obs: np.ndarray, labels: IntArray, at_goal: np.ndarray, spec: ObservationSpec, cfg: RolloutConfig,
               rng: np.random.Generator) -> np.ndarray:
    alone = obs[:, spec.channels.index("agents")].reshape(len(obs), -1).max(axis=1) == 0 if "agents" in spec.channels else True
    trivial = at_goal & alone & (labels == 0)
    rate = np.where(trivial, cfg.trivial_rate, cfg.sample_rate)
    return np.asarray(rng.random(len(labels)) < rate)


def rollout_samples(
    instance: Instance, learner: LocalPolicy, config: RolloutConfig, rng: np.random.Generator,
    expert: Expert | None = None,
) -> tuple[Samples, bool]:
    """Run one mixed expert/learner episode and return its kept samples and whether it succeeded.

    Args:
        instance: the episode (its ``max_steps`` is the limit).
        learner: the current policy; it also builds the observations (its spec is used).
        config: mixing and sampling rates.
        rng: randomness of mixing and sampling.
        expert: the labeller (default :class:`PibtExpert` with seed 0).
    """
    env = Env(instance)
    expert = expert or PibtExpert()
    expert.reset(env)
    learner.reset(instance)
    spec = learner.spec
    parts: list[Samples] = []
    stalled = 0
    while env.step_count < instance.max_steps and not env.done():
        obs = learner.observe(env)
        nxt = expert.next_cells(env)
        labels = np.asarray(np.argmax(env.neighbours[env.flat_positions] == nxt[:, None], axis=1), dtype=np.int64)
        keep = _keep_mask(obs, labels, env.at_goal(), spec, config, rng)
        if keep.any():
            parts.append(Samples(quantise(obs[keep], spec), labels[keep]))
        before = env.flat_positions
        if config.beta >= 1.0 or rng.random() < config.beta:
            env.move_to(nxt)
        else:
            env.step(greedy_actions(learner.probs(obs, env.step_count)))
        stalled = stalled + 1 if np.array_equal(before, env.flat_positions) else 0
        if stalled >= config.stall_limit:
            break
    return Samples.concat(parts, spec), env.done()
