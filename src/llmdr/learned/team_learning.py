"""Imitation training of the DHC and DCC team networks with the same rounds as the local policy.

A rollout records whole team steps (every agent's window, the positions, the previous
actions DCC sees, the expert's labels in the network's action order). A gradient step
unrolls ``chunk`` consecutive steps of one episode from a zero hidden state, with the
communication of each step, and takes the cross-entropy of the Q-values against the
expert's actions. The result is saved as a state dict in the published key layout, so
``--policy dhc:best.pth`` / ``dcc:best.pth`` loads it like an original checkpoint.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from llmdr.env import Env
from llmdr.instance import Instance
from llmdr.learned.dcc import DccConfig, DccNet
from llmdr.learned.dhc import DhcConfig, DhcNet
from llmdr.learned.expert import PibtExpert, moves_to_actions
from llmdr.learned.rollouts import RolloutConfig, dequantise, quantise
from llmdr.learned.torch_policy import TeamPolicy
from llmdr.policies import greedy_actions


@dataclass
class TeamEpisode:
    """One rollout, step by step: obs ``(T, N, C, S, S)`` int8, positions ``(T, N, 2)``,
    last actions ``(T, N)`` (network order, -1 for none), labels ``(T, N)`` (network order)."""

    obs: np.ndarray
    positions: np.ndarray
    last: np.ndarray
    labels: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


class TeamLearner:
    """A :class:`~llmdr.learned.training.Learner` for ``arch`` ``dhc`` or ``dcc``."""

    suffix = ".pth"

    def __init__(self, config: Any, out: Path) -> None:
        self.config, self.out, self.spec = config, out, config.spec
        if config.arch == "dhc":
            self.model: DhcNet | DccNet = DhcNet(DhcConfig(radius=config.radius, cnn_channel=config.net_width, hidden_dim=config.net_hidden))
        else:
            self.model = DccNet(DccConfig(radius=config.radius, hidden_dim=config.net_hidden))
        self._policy = TeamPolicy(self.model, config.arch, outside_is_obstacle=False, threads=None)

    def policy(self) -> TeamPolicy:
        return self._policy

    def collect(self, instance: Instance, config: RolloutConfig, rng: np.random.Generator) -> tuple[TeamEpisode, bool]:
        env, expert, pol = Env(instance), PibtExpert(), self._policy
        expert.reset(env)
        pol.reset(instance)
        steps: list[tuple[np.ndarray, ...]] = []
        while env.step_count < instance.max_steps and not env.done():
            last = pol._last_actions(env).numpy()
            last_idx = np.where(last.any(axis=1), last.argmax(axis=1), -1)
            nxt = expert.next_cells(env)
            labels = pol._to_net[moves_to_actions(env.neighbours, env.flat_positions, nxt)]
            steps.append((quantise(pol.builder.observe(env.positions), self.spec), env.positions.copy(), last_idx, labels))
            probs = pol.action_probs(env)  # advances the hidden state every step, whoever acts
            if rng.random() < config.beta:
                env.move_to(nxt)
            else:
                env.step(greedy_actions(probs))
        if not steps:
            n = instance.num_agents
            return TeamEpisode(np.zeros((0, n, *self.spec.shape), np.int8), np.zeros((0, n, 2), np.int64),
                               np.zeros((0, n), np.int64), np.zeros((0, n), np.int64)), env.done()
        obs, pos, last, lab = (np.stack(x) for x in zip(*steps))
        return TeamEpisode(obs, pos, last.astype(np.int64), lab.astype(np.int64)), env.done()

    def merge(self, parts: list[Any], limit: int) -> list[TeamEpisode]:
        episodes = [e for p in parts for e in (p if isinstance(p, list) else [p]) if len(e)]
        total, keep = 0, cast(list[TeamEpisode], [])
        for e in reversed(episodes):
            total += len(e) * e.labels.shape[1]
            if total > limit and keep:
                break
            keep.append(e)
        return keep[::-1]

    def size(self, data: list[TeamEpisode]) -> int:
        return int(sum(e.labels.size for e in data))

    def save_shard(self, path: Path, data: list[TeamEpisode]) -> None:
        arrays = {f"{i}_{k}": getattr(e, k) for i, e in enumerate(data) for k in ("obs", "positions", "last", "labels")}
        np.savez(path, **arrays)

    def load_shard(self, path: Path) -> list[TeamEpisode]:
        with np.load(path) as z:
            n = len({k.split("_")[0] for k in z.files})
            return [TeamEpisode(z[f"{i}_obs"], z[f"{i}_positions"], z[f"{i}_last"], z[f"{i}_labels"]) for i in range(n)]

    def _chunks(self, data: list[TeamEpisode]) -> list[tuple[int, int]]:
        return [(i, s) for i, e in enumerate(data) for s in range(0, len(e), self.config.chunk)]

    def num_batches(self, data: list[TeamEpisode]) -> int:
        return len(self._chunks(data))

    def batches(self, data: list[TeamEpisode], rng: np.random.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        chunks = self._chunks(data)
        for k in rng.permutation(len(chunks)):
            i, start = chunks[k]
            e = data[i]
            hidden = None
            logits = []
            for t in range(start, min(start + self.config.chunk, len(e))):
                obs = torch.from_numpy(dequantise(e.obs[t], self.spec))
                pos = torch.from_numpy(e.positions[t].astype(np.int64))
                if isinstance(self.model, DccNet):
                    last = torch.zeros((len(pos), 5))
                    has = e.last[t] >= 0
                    last[torch.from_numpy(has), torch.from_numpy(e.last[t][has])] = 1.0
                    q, hidden = self.model.team_step(obs, last, pos, hidden)
                else:
                    q, hidden = self.model.team_step(obs, pos, hidden)
                logits.append(q)
            yield torch.cat(logits), torch.from_numpy(e.labels[start:start + len(logits)].reshape(-1))

    def export(self, path: Path, metadata: dict[str, str]) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(self.model.state_dict(), path)
        return path
