"""Imitation training of the team networks (DHC, DCC, PRIMAL, SACHA, EPH) with the same rounds as the local policy.

A rollout runs the learner as a :class:`~llmdr.learned.team_onnx.StepPolicy` (torch) and records
whole team steps: the inputs its step took (``TeamArch.inputs``), the expert's labels in ``Action``
order, and the recurrent state at every ``chunk``-th step. A gradient step unrolls ``chunk``
consecutive steps of one episode through :class:`~llmdr.learned.team_export.StepModule`, starting
from the state the rollout had there (stored state, as in R2D2; zeros at the episode start), and
takes the cross-entropy of the scores against the expert's actions. Each round is saved as a state
dict in the published key layout, so ``--policy dhc:best.pth`` (``primal:``, ...) loads it like an
original checkpoint; :func:`~llmdr.learned.team_export.export_team_onnx` makes the ONNX model.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from llmdr.env import Env
from llmdr.instance import Instance
from llmdr.learned.expert import make_expert, moves_to_actions
from llmdr.learned.rollouts import RolloutConfig
from llmdr.learned.team_export import StepModule, build_team_net, step_policy
from llmdr.learned.team_onnx import StepPolicy
from llmdr.policies import greedy_actions

PACK_SCALE = 8.0  # float inputs that are multiples of 1/8 in [-16, 16) are stored exactly as int8


def pack(x: np.ndarray) -> tuple[np.ndarray, float]:
    """Compact storage of one input array: ``(int8, 8)`` when exact, float16 otherwise (scale 0), ints as int32."""
    if x.dtype.kind in "iu":
        return x.astype(np.int32), 1.0
    scaled = x * PACK_SCALE
    if np.array_equal(scaled, np.rint(scaled)) and (np.abs(scaled) <= 127).all():
        return scaled.astype(np.int8), PACK_SCALE
    return x.astype(np.float16), 0.0


def unpack(x: np.ndarray, scale: float) -> np.ndarray:
    """The inverse of :func:`pack`: float32 (or int64 for integer inputs)."""
    if scale == 1.0:
        return x.astype(np.int64)
    return x.astype(np.float32) / np.float32(scale) if scale else x.astype(np.float32)


@dataclass
class TeamEpisode:
    """One rollout, step by step.

    Attributes:
        inputs: each input ``(T, N, ...)``, packed (:func:`pack`).
        scales: each input's pack scale.
        labels: ``(T, N)`` the expert's ``Action``.
        starts: each state ``(ceil(T / every), N, size)`` float16, the state before steps ``0, every, 2 * every, ...``.
        every: the spacing of ``starts``.
    """

    inputs: dict[str, np.ndarray]
    scales: dict[str, float]
    labels: np.ndarray
    starts: tuple[np.ndarray, ...]
    every: int

    def __len__(self) -> int:
        return len(self.labels)


class TeamLearner:
    """A :class:`~llmdr.learned.training.Learner` for the team architectures."""

    suffix = ".pth"

    def __init__(self, config: Any, out: Path) -> None:
        self.config, self.out = config, out
        self.model = build_team_net(config.arch, config.width, config.hidden, config.radius)
        self.step = StepModule(self.model)
        self.arch = self.step.arch
        # SACHA is built with its memory at zeros, as its published evaluation runs it: the state sacha.py carries
        # (the latent sum) feeds back unbounded, and training on it diverges (loss 1e5, NaN within a quick round).
        self._policy = step_policy(self.model, "learner")
        self.memory = self._policy.memory

    def policy(self) -> StepPolicy:
        return self._policy

    def collect(self, instance: Instance, config: RolloutConfig, rng: np.random.Generator) -> tuple[TeamEpisode, bool]:
        env, pol, every = Env(instance), self._policy, self.config.chunk
        expert = make_expert(self.config.expert, self.config.seed)
        expert.reset(env)
        pol.reset(instance)
        feeds: list[dict[str, np.ndarray]] = []
        labels: list[np.ndarray] = []
        starts: list[tuple[np.ndarray, ...]] = []
        while env.step_count < instance.max_steps and not env.done():
            if env.step_count % every == 0:
                assert pol.state is not None
                starts.append(pol.state.memory.state)
            probs = pol.action_probs(env)
            feeds.append(pol.last_feed)
            nxt = expert.next_cells(env)
            labels.append(moves_to_actions(env.neighbours, env.flat_positions, nxt))
            if rng.random() < config.beta:
                env.move_to(nxt)
            else:
                env.step(greedy_actions(probs))
        return self._episode(feeds, labels, starts, instance.num_agents), env.done()

    def _episode(self, feeds: list[dict[str, np.ndarray]], labels: list[np.ndarray], starts: list[tuple[np.ndarray, ...]],
                 n: int) -> TeamEpisode:
        packed = {name: pack(np.stack([f[name] for f in feeds])) for name in self.arch.inputs} if feeds else {}
        states = tuple(np.stack([s[k] for s in starts]).astype(np.float16) for k in range(len(self.arch.states))) if starts else ()
        return TeamEpisode({k: v[0] for k, v in packed.items()}, {k: v[1] for k, v in packed.items()},
                           np.stack(labels).astype(np.int64) if labels else np.zeros((0, n), np.int64), states, self.config.chunk)

    def merge(self, parts: list[Any], limit: int) -> list[TeamEpisode]:
        episodes = [e for p in parts for e in (p if isinstance(p, list) else [p]) if len(e)]
        total, keep = 0, list[TeamEpisode]()
        for e in reversed(episodes):
            total += e.labels.size
            if total > limit and keep:
                break
            keep.append(e)
        return keep[::-1]

    def size(self, data: list[TeamEpisode]) -> int:
        return int(sum(e.labels.size for e in data))

    def save_shard(self, path: Path, data: list[TeamEpisode]) -> None:
        arrays: dict[str, np.ndarray] = {}
        for i, e in enumerate(data):
            arrays |= {f"{i}_in_{k}": v for k, v in e.inputs.items()}
            arrays |= {f"{i}_scale_{k}": np.array(s, np.float32) for k, s in e.scales.items()}
            arrays |= {f"{i}_start_{k}": s for k, s in enumerate(e.starts)}
            arrays |= {f"{i}_labels": e.labels, f"{i}_every": np.array(e.every, np.int64)}
        np.savez(path, **arrays)  # type: ignore[arg-type]

    def load_shard(self, path: Path) -> list[TeamEpisode]:
        with np.load(path) as z:
            count = len({k.split("_")[0] for k in z.files})
            return [TeamEpisode({k: z[f"{i}_in_{k}"] for k in self.arch.inputs}, {k: float(z[f"{i}_scale_{k}"]) for k in self.arch.inputs},
                                z[f"{i}_labels"], tuple(z[f"{i}_start_{k}"] for k in range(len(self.arch.states))), int(z[f"{i}_every"]))
                    for i in range(count)]

    def _chunks(self, data: list[TeamEpisode]) -> list[tuple[int, int]]:
        return [(i, s) for i, e in enumerate(data) for s in range(0, len(e), self.config.chunk)]

    def num_batches(self, data: list[TeamEpisode]) -> int:
        every = len(self._chunks(data))
        return min(every, self.config.team_batches) if self.config.team_batches else every

    def _start_state(self, e: TeamEpisode, start: int) -> tuple[torch.Tensor, ...]:
        """The rollout's state before step ``start`` when it was stored, else zeros."""
        n = e.labels.shape[1]
        if start % e.every == 0 and e.starts and start // e.every < len(e.starts[0]):
            return tuple(torch.from_numpy(s[start // e.every].astype(np.float32)) for s in e.starts)
        return tuple(torch.zeros((n, size)) for size in self._policy.state_sizes)

    def batches(self, data: list[TeamEpisode], rng: np.random.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        chunks = self._chunks(data)
        perm = torch.from_numpy(self._policy.perm)
        for k in rng.permutation(len(chunks))[: self.num_batches(data)]:
            i, start = chunks[k]
            e = data[i]
            state = self._start_state(e, start)
            logits = []
            for t in range(start, min(start + self.config.chunk, len(e))):
                feed = (torch.from_numpy(unpack(e.inputs[name][t], e.scales[name])) for name in self.arch.inputs)
                scores, *rest = self.step(*feed, *state)
                state = tuple(rest) if self.memory else state
                logits.append(scores[:, perm])
            yield torch.cat(logits), torch.from_numpy(e.labels[start:start + len(logits)].reshape(-1))

    def export(self, path: Path, metadata: dict[str, str]) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(self.model.state_dict(), path)
        return path
