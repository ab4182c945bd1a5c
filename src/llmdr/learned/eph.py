"""EPH (Tang et al., IROS 2024, ai4co/eph-mapf): the Q-network with attention communication and its inference tricks.

Written from the paper and the layout of the published ``src/models/eph.py`` (``Network``).
The encoder, GRU, selective (decision-causal) communication mask and dueling head are DCC's
(:mod:`llmdr.learned.dcc`); each of the request and reply rounds is EPH's communication layer:
layer-normalised hidden state, position-aware multi-head messages, a GRU update from the
aggregated message, then a feed-forward block on the normalised result and a second GRU.
The observation is DHC's 6 channels, radius 4, with cells outside the map free. State-dict
keys (defaults)::

    obs_encoder.{0,2,4,6}.{weight,bias}   (64, 6, 3, 3) (128, 64, 3, 3) (192, 128, 3, 3) (256, 192, 3, 3)
    recurrent.{weight_ih,weight_hh,bias_ih,bias_hh}   (768, 261), (768, 256), (768,), (768,)
    comm.{request_comm,reply_comm}.norm{1,2}.{weight,bias}       (256,)
    comm.{request_comm,reply_comm}.feed_forward.{0,2}.{weight,bias}  (128, 256), (128,); (256, 128), (256,)
    comm.{request_comm,reply_comm}.position_embeddings.{weight,bias}  (16, 81), (16,)
    comm.{request_comm,reply_comm}.message_{key,value}.{weight,bias}  (128, 272), (128,)
    comm.{request_comm,reply_comm}.hidden_query.{weight,bias}    (128, 256), (128,)
    comm.{request_comm,reply_comm}.head_agg.{weight,bias}        (128, 128), (128,)
    comm.{request_comm,reply_comm}.gru1.{weight_ih,weight_hh,bias_ih,bias_hh}  (768, 128), (768, 256), ...
    comm.{request_comm,reply_comm}.gru2.{weight_ih,weight_hh,bias_ih,bias_hh}  (768, 256), (768, 256), ...
    adv.{weight,bias} (5, 256), (5,);  state.{weight,bias} (1, 256), (1,)

EPH's action order is up, down, left, right, stay (:data:`EPH_ACTIONS`).

Inference tricks (:class:`EphTricks`; all off is EPH*, the network alone, as in the paper's
Table 1): *value-based tie-breaking* (agents whose moves collide, head-on or on a cell: the one
with the lower Q-value of its move takes its next best action), *hybrid guidance* (an agent off
its goal with no unfinished agent within ``active_radius`` takes a shortest-path step instead of
the network's action) and the *advanced escape policy* (an agent oscillating between two cells
over its last four steps takes a shortest-path step around the cells claimed by agents of higher
priority). An action chosen by a trick is given the top probability (swapped with the network's
own top action), so the base step's argmax follows it while the rest of the distribution stays
the network's. EPH's *ensemble* runs whole episodes under several trick settings and keeps the
best; it is not a per-step policy: :mod:`llmdr.learned.eph_ensemble` (``--policy eph:CKPT,ensemble=1``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from llmdr.distances import distance_fields, neighbour_table
from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.dcc import CommLayer, DccConfig, DccNet, dcc_config_from_state
from llmdr.learned.eph_tricks import (  # noqa: F401 (re-exported: the tricks belong to EPH)
    ASTAR_KINDS,
    EPH_FULL,
    EPH_OPTION_NAMES,
    EphTricks,
    EphWorld,
    eph_actions,
    eph_tricks_from_options,
    escape,
    hybrid_guidance,
    path_step,
    promote,
    tie_break,
)
from llmdr.learned.torch_policy import NetPolicy, load_strict, one_hot_previous, read_state_dict
from llmdr.observations import DHC_CHANNELS, ObservationBuilder, ObservationSpec
from llmdr.policies import softmax
from llmdr.types import FloatArray, IntArray

EPH_ACTIONS = ("up", "down", "left", "right", "stay")


class EphCommLayer(CommLayer):
    """EPH's communication layer: DCC's messages, then GRU, feed-forward and a second GRU."""

    def __init__(self, config: DccConfig) -> None:
        super().__init__(config)
        d, mh = config.hidden_dim, config.message_dim * config.num_heads
        del self.norm, self.update
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.feed_forward = nn.Sequential(nn.Linear(d, mh), nn.ReLU(), nn.Linear(mh, d))
        self.gru1 = nn.GRUCell(mh, d)
        self.gru2 = nn.GRUCell(d, d)

    def forward(self, hidden: torch.Tensor, relative: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        n = hidden.shape[0]
        h = self.norm1(hidden)
        pos = self.position_embeddings(self._position_code(relative))  # (N, N, p): sender i, receiver j
        sender = torch.cat((h[:, None, :].expand(n, n, -1), pos), dim=2)
        key = self.message_key(sender).view(n, n, self.num_heads, self.message_dim)
        value = self.message_value(sender).view(n, n, self.num_heads, self.message_dim)
        query = self.hidden_query(h).view(1, n, self.num_heads, self.message_dim)
        score = (query * key).sum(dim=3, keepdim=True) / self.message_dim**0.5
        score = score.masked_fill(~mask[:, :, None, None], torch.finfo(score.dtype).min)
        message = self.head_agg((value * torch.softmax(score, dim=0)).sum(dim=0).reshape(n, -1))
        first = self.gru1(message, hidden)
        out = self.gru2(self.feed_forward(self.norm2(first)), first)
        return torch.where(mask.any(dim=0)[:, None], out, hidden)


class EphComm(nn.Module):
    """Request round with the mask, reply round with its transpose."""

    def __init__(self, config: DccConfig) -> None:
        super().__init__()
        self.request_comm = EphCommLayer(config)
        self.reply_comm = EphCommLayer(config)

    def forward(self, hidden: torch.Tensor, relative: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        if not torch.jit.is_tracing() and not bool(mask.any()):  # a shortcut; traced (ONNX): the same via where
            return hidden
        return self.reply_comm(self.request_comm(hidden, relative, mask), relative, mask.t())


class EphNet(DccNet):
    """EPH's Q-network: DCC's ``team_step`` (windows, previous actions, positions, hidden) with EPH's communication."""

    def __init__(self, config: DccConfig | None = None) -> None:
        super().__init__(config)
        self.comm = EphComm(self.config)  # type: ignore[assignment]


def eph_config_from_state(state: dict[str, torch.Tensor], selective: bool = True, max_comm_agents: int = 3) -> DccConfig:
    """Sizes read off an EPH state dict (laid out like DCC's apart from the communication layers)."""
    return dcc_config_from_state(state, selective, max_comm_agents)


@dataclass(frozen=True)
class EphMemory:
    """EPH's memory: the GRU state and, for the escape policy, the last four positions."""

    hidden: torch.Tensor | None  # (N, hidden_dim)
    history: IntArray  # (N, 4, 2) positions, most recent first (-1 before the episode)


class EphPolicy(NetPolicy):
    """An :class:`EphNet` driving the team, with the inference tricks of ``tricks``.

    Args:
        net: the network.
        tricks: which tricks run (default: none, EPH*).
        name: the policy's name.
    """

    def __init__(self, net: EphNet, tricks: EphTricks | None = None, name: str = "eph", threads: int | None = 1) -> None:
        super().__init__(name, EPH_ACTIONS, threads)
        self.net = net.eval()
        self.tricks = tricks or EphTricks()
        self.builder = ObservationBuilder(ObservationSpec(net.config.radius, DHC_CHANNELS, outside_is_obstacle=False))
        self.world: EphWorld | None = None

    def prepare(self, instance: Instance) -> None:
        fields = distance_fields(instance.grid, [tuple(g) for g in instance.goals.tolist()])
        self.builder.reset(instance.grid, instance.goals, fields)
        self.world = EphWorld(neighbour_table(instance.grid), instance.grid.width, np.asarray(instance.goals), fields)

    def initial_memory(self, instance: Instance) -> Any:
        return EphMemory(None, np.full((instance.num_agents, 4, 2), -1, np.int64))

    def decide(self, env: Env, memory: Any, previous: IntArray) -> tuple[np.ndarray, Any]:
        obs = torch.from_numpy(self.builder.observe(env.positions))
        q, hidden = self.net.team_step(obs, one_hot_previous(previous), torch.from_numpy(env.positions), memory.hidden)
        history = np.concatenate((env.positions[:, None, :], memory.history[:, :3]), axis=1)
        return q.numpy(), EphMemory(hidden, history)

    def to_probs(self, scores: FloatArray, env: Env, memory: Any) -> FloatArray:
        probs = softmax(scores)
        if not self.tricks.any:
            return probs
        assert self.world is not None
        ours = eph_actions(scores, env.positions, memory.history, self.world, self.tricks)
        return promote(probs, ours)


def load_eph(path: str | Path, tricks: EphTricks | None = None, selective: bool = True, threads: int | None = 1) -> EphPolicy:
    """``--policy eph:CKPT`` (EPH*, no tricks) or ``eph:CKPT,full=1`` / ``eph:CKPT,tie_break=1,...``."""
    state = read_state_dict(path)
    try:
        net = EphNet(eph_config_from_state(state, selective))
    except KeyError as exc:
        raise PolicyError(f"{path}: not an EPH checkpoint (no key {exc})") from exc
    load_strict(net, state, str(path))
    tricks = tricks or EphTricks()
    label = "eph" if tricks.any else "eph*"
    return EphPolicy(net, tricks, f"{label}:{Path(path).name}", threads)
