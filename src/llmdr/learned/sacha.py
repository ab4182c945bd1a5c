"""SACHA (Lin and Ma, 2023): the heuristic-based attention policy, with and without communication.

Written from the paper and the layout of the published ``model.py`` (``AttentionPolicy``).
Each agent looks at the ``K`` nearest agents in its 9x9 view (itself first): for each, a
``(3, 9, 9)`` slot of its own obstacle window, that agent's position and that agent's
heuristic (BFS distance to *its* goal) seen through the observer's window. A CNN (3x3
convolution, three residual blocks, 1x1 convolution to 16 channels) encodes every slot, a GRU
cell (the agent's memory) updates it, a multi-head attention block mixes the ``K`` slots and
their sum is the agent's latent; SACHA(C) then passes latents over the in-view graph with two
GCN layers. A dueling head gives Q-values; the policy is their softmax. State-dict keys
(defaults; the same for SACHA and SACHA(C))::

    obs_encoder.0.{weight,bias}                   (128, 3, 3, 3), (128,)
    obs_encoder.{2,3,4}.conv{1,2}.{weight,bias}   (128, 128, 3, 3), (128,)
    obs_encoder.5.{weight,bias}                   (16, 128, 1, 1), (16,)
    memory_encoder.{weight_ih,weight_hh,bias_ih,bias_hh}   (768, 1296), (768, 256), (768,), (768,)
    mha_block.W_{Q,K,V}.{weight,bias}             (512, 256), (512,)
    mha_block.W_O.weight                          (256, 512)
    mha_block.mha.in_proj_{weight,bias}           (1536, 512), (1536,)
    mha_block.mha.out_proj.{weight,bias}          (512, 512), (512,)
    comm_block.gcn_{1,2}.{weight,bias}            (256, 256), (256,)
    value_decoder.{weight,bias} (1, 256), (1,);  advantage_decoder.{weight,bias} (5, 256), (5,)

The published checkpoint is ``{"policy": {"policy", "target_policy", ...}, "critic": ...}``;
its evaluation loads ``target_policy`` (so does ``sacha:CKPT``). SACHA's action order is
up, down, left, right, stay (:data:`SACHA_ACTIONS`).

Two choices where the published code is ambiguous, both options of :class:`SachaConfig`: the
published ``forward`` pairs slot ``k`` with row ``k`` of the hidden state and its evaluation
keeps the hidden state at zeros. With ``memory=True`` (default) each agent's slots are
updated from that agent's own hidden state, which is carried between steps (the paper's
memory); ``memory=False`` keeps it at zeros as the published evaluation does. The GCN
adjacency is the published one: agents in each other's view, no self-loops, unnormalised.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
from llmdr.learned.team_obs import SachaObservation
from llmdr.learned.torch_policy import NetPolicy, load_strict, read_state_dict
from llmdr.types import IntArray

SACHA_ACTIONS = ("up", "down", "left", "right", "stay")


@dataclass(frozen=True)
class SachaConfig:
    """SACHA's sizes and options (defaults: the published configuration).

    Attributes:
        radius: view radius (4: a 9x9 field of view).
        k_obs: slots per agent, the nearest agents in view, itself first (3).
        hidden_channels: CNN channels (128).
        hidden_dim: GRU and latent size (256).
        num_heads: attention heads (2).
        communication: SACHA(C): the GCN over agents in view (False: SACHA).
        memory: carry each agent's GRU state between steps (see the module docstring).
        heuristic: the heuristic channel's scaling: ``map`` (published) or ``view`` (llmdr's trained weights; see
            :class:`~llmdr.learned.team_obs.SachaObservation`). It leaves no trace in the state dict.
    """

    radius: int = 4
    k_obs: int = 3
    hidden_channels: int = 128
    hidden_dim: int = 256
    num_heads: int = 2
    communication: bool = False
    memory: bool = True
    heuristic: str = "map"

    @property
    def fov(self) -> int:
        return 2 * self.radius + 1


class ResBlock(nn.Module):
    """Two 3x3 convolutions with a skip connection (SACHA's names ``conv1`` / ``conv2``)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.conv2(F.relu(self.conv1(x))) + x)


class MHABlock(nn.Module):
    """Projections to ``dim * heads``, torch multi-head attention over the slots, projection back to ``dim``."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.W_Q = nn.Linear(dim, dim * num_heads)
        self.W_K = nn.Linear(dim, dim * num_heads)
        self.W_V = nn.Linear(dim, dim * num_heads)
        self.W_O = nn.Linear(dim * num_heads, dim, bias=False)
        self.mha = nn.MultiheadAttention(dim * num_heads, num_heads, batch_first=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(N, K, dim)`` -> ``(N, K, dim)``."""
        out, _ = self.mha(self.W_Q(x), self.W_K(x), self.W_V(x), need_weights=False)
        return self.W_O(out)


class GCNLayer(nn.Module):
    """``adj @ (x @ weight + bias)`` (weight stored ``(in, out)`` as in SACHA)."""

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(out_features))
        nn.init.xavier_uniform_(self.weight)

    def forward(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        return adj @ (x @ self.weight + self.bias)


class CommBlock(nn.Module):
    """SACHA(C)'s two GCN layers (ReLU between; dropout is off at inference)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.gcn_1 = GCNLayer(dim, dim)
        self.gcn_2 = GCNLayer(dim, dim)

    def forward(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        return self.gcn_2(F.relu(self.gcn_1(x, adj)), adj)


class SachaNet(nn.Module):
    """SACHA's policy network: ``team_step`` maps slots, positions and memory to Q-values and the new memory."""

    def __init__(self, config: SachaConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or SachaConfig()
        c, d = config.hidden_channels, config.hidden_dim
        self.obs_encoder = nn.Sequential(
            nn.Conv2d(3, c, 3, padding=1), nn.ReLU(True),
            ResBlock(c), ResBlock(c), ResBlock(c),
            nn.Conv2d(c, 16, 1), nn.ReLU(True),
            nn.Flatten(),
        )
        self.memory_encoder = nn.GRUCell(16 * config.fov**2, d)
        self.mha_block = MHABlock(d, config.num_heads)
        self.comm_block = CommBlock(d)
        self.value_decoder = nn.Linear(d, 1)
        self.advantage_decoder = nn.Linear(d, 5)

    def team_step(
        self, obs: torch.Tensor, positions: torch.Tensor, hidden: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of a team.

        Args:
            obs: ``(N, K, 3, S, S)`` slots.
            positions: ``(N, 2)`` cells (SACHA(C)'s adjacency).
            hidden: ``(N, hidden_dim)`` memory, or ``None`` (zeros).

        Returns:
            ``(N, 5)`` Q-values in :data:`SACHA_ACTIONS` order and the ``(N, hidden_dim)`` new memory: the
            GRU state of the agent's own slot (feeding back the summed attention output instead grows
            without bound over an episode).
        """
        n, k = obs.shape[:2]
        d = self.config.hidden_dim
        code = self.obs_encoder(obs.reshape(n * k, *obs.shape[2:]))
        h0 = None if hidden is None else hidden.repeat_interleave(k, dim=0)
        memory = self.memory_encoder(code, h0).view(n, k, d)  # each slot's GRU state
        slots = self.mha_block(memory)
        latent = slots.sum(dim=1)
        if self.config.communication:
            latent = self.comm_block(latent, sacha_adjacency(positions, self.config.radius))
        adv = self.advantage_decoder(latent)
        q = self.value_decoder(latent) + adv - adv.mean(dim=1, keepdim=True)
        return q, memory[:, 0]  # the agent's own slot (slot 0): a GRU state, bounded, carried to the next step


def sacha_adjacency(positions: torch.Tensor, radius: int) -> torch.Tensor:
    """``(N, N)`` float: 1 where two different agents are in each other's view."""
    diff = (positions[:, None, :] - positions[None, :, :]).abs()
    adj = (diff <= radius).all(dim=2) & ~(torch.eye(positions.shape[0]) > 0)
    return adj.float()


def sacha_config_from_state(state: dict[str, torch.Tensor], communication: bool = False, memory: bool = True,
                            k_obs: int = 3, heuristic: str = "map") -> SachaConfig:
    """Sizes read off a SACHA state dict (``communication``, ``memory``, ``k_obs`` and ``heuristic`` leave no trace in it)."""
    conv = state["obs_encoder.0.weight"]
    d = state["memory_encoder.weight_hh"].shape[1]
    side = round((state["memory_encoder.weight_ih"].shape[1] / 16) ** 0.5)
    return SachaConfig(radius=(side - 1) // 2, k_obs=k_obs, hidden_channels=conv.shape[0], hidden_dim=d,
                       num_heads=state["mha_block.W_Q.weight"].shape[0] // d, communication=communication, memory=memory,
                       heuristic=heuristic)


class SachaPolicy(NetPolicy):
    """A :class:`SachaNet` driving the whole team; the GRU state is the policy memory.

    Args:
        net: the network.
        name: the policy's name.
    """

    def __init__(self, net: SachaNet, name: str = "sacha", threads: int | None = 1) -> None:
        super().__init__(name, SACHA_ACTIONS, threads)
        self.net = net.eval()
        self.observation = SachaObservation(net.config.radius, net.config.k_obs, net.config.heuristic)

    def prepare(self, instance: Instance) -> None:
        self.observation.reset(instance)

    def decide(self, env: Env, memory: Any, previous: IntArray) -> tuple[np.ndarray, Any]:
        obs = torch.from_numpy(self.observation.observe(env.positions))
        q, hidden = self.net.team_step(obs, torch.from_numpy(env.positions), memory)
        return q.numpy(), (hidden if self.net.config.memory else None)


SACHA_NESTED = (("policy", "target_policy"), ("target_policy",), ("policy", "policy"))


def load_sacha(path: str | Path, communication: bool = False, memory: bool = True, threads: int | None = 1,
               heuristic: str = "map") -> SachaPolicy:
    """``--policy sacha:CKPT`` (``sacha:CKPT,comm=1`` for SACHA(C); ``heuristic=view`` for weights trained by llmdr):
    the published checkpoint or a bare state dict."""
    state = read_state_dict(path, SACHA_NESTED)
    try:
        net = SachaNet(sacha_config_from_state(state, communication, memory, heuristic=heuristic))
    except KeyError as exc:
        raise PolicyError(f"{path}: not a SACHA checkpoint (no key {exc})") from exc
    load_strict(net, state, str(path))
    return SachaPolicy(net, f"sacha{'c' if communication else ''}:{Path(path).name}", threads)
