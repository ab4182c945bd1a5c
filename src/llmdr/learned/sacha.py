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
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import nn

from llmdr.distances import UNREACHABLE, distance_fields
from llmdr.env import Env
from llmdr.errors import PolicyError
from llmdr.instance import Instance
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
    """

    radius: int = 4
    k_obs: int = 3
    hidden_channels: int = 128
    hidden_dim: int = 256
    num_heads: int = 2
    communication: bool = False
    memory: bool = True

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
            ``(N, 5)`` Q-values in :data:`SACHA_ACTIONS` order and the ``(N, hidden_dim)`` new memory.
        """
        n, k = obs.shape[:2]
        d = self.config.hidden_dim
        code = self.obs_encoder(obs.reshape(n * k, *obs.shape[2:]))
        h0 = None if hidden is None else hidden.repeat_interleave(k, dim=0)
        slots = self.mha_block(self.memory_encoder(code, h0).view(n, k, d))
        latent = slots.sum(dim=1)
        if self.config.communication:
            latent = self.comm_block(latent, sacha_adjacency(positions, self.config.radius))
        adv = self.advantage_decoder(latent)
        q = self.value_decoder(latent) + adv - adv.mean(dim=1, keepdim=True)
        return q, slots.sum(dim=1)


def sacha_adjacency(positions: torch.Tensor, radius: int) -> torch.Tensor:
    """``(N, N)`` float: 1 where two different agents are in each other's view."""
    diff = (positions[:, None, :] - positions[None, :, :]).abs()
    adj = (diff <= radius).all(dim=2) & ~torch.eye(len(positions), dtype=torch.bool)
    return adj.float()


def sacha_config_from_state(state: dict[str, torch.Tensor], communication: bool = False, memory: bool = True,
                            k_obs: int = 3) -> SachaConfig:
    """Sizes read off a SACHA state dict (``communication``, ``memory`` and ``k_obs`` leave no trace in it)."""
    conv = state["obs_encoder.0.weight"]
    d = state["memory_encoder.weight_hh"].shape[1]
    side = round((state["memory_encoder.weight_ih"].shape[1] / 16) ** 0.5)
    return SachaConfig(radius=(side - 1) // 2, k_obs=k_obs, hidden_channels=conv.shape[0], hidden_dim=d,
                       num_heads=state["mha_block.W_Q.weight"].shape[0] // d, communication=communication, memory=memory)


class SachaObservation:
    """SACHA's ``(N, K, 3, S, S)`` slots (see the module docstring), vectorised over agents.

    The heuristic of a cell is its BFS distance to the slot agent's goal divided by
    ``max(height, width) ** 2`` (1 where unreachable or outside the map, as in SACHA);
    cells outside the map are obstacles. Empty slots (fewer than ``K`` agents in view) are zeros.
    """

    def __init__(self, radius: int = 4, k_obs: int = 3) -> None:
        self.radius, self.k_obs = radius, k_obs

    def reset(self, instance: Instance) -> None:
        r, grid = self.radius, instance.grid
        fields = distance_fields(grid, [tuple(g) for g in instance.goals.tolist()])
        scale = float(max(grid.height, grid.width) ** 2)
        heur = np.where(fields >= UNREACHABLE, 1.0, fields / scale).astype(np.float32)
        self.heuristic = np.pad(heur, ((0, 0), (r, r), (r, r)), constant_values=1.0)
        self.obstacles = np.pad(grid.obstacles.astype(np.float32), r, constant_values=1.0)

    def observed(self, positions: IntArray) -> tuple[IntArray, npt.NDArray[np.bool_]]:
        """``(N, K)`` slot agents (nearest in view by Manhattan distance, ties by index) and ``(N, K)`` filled."""
        diff = np.abs(positions[:, None, :] - positions[None, :, :])
        in_view = (diff <= self.radius).all(axis=2)
        dist = np.where(in_view, diff.sum(axis=2), np.iinfo(np.int64).max)
        order = np.argsort(dist, axis=1, kind="stable")[:, : self.k_obs]
        filled = np.take_along_axis(in_view, order, axis=1)
        short = self.k_obs - order.shape[1]  # a team smaller than K
        if short > 0:
            order, filled = np.pad(order, ((0, 0), (0, short))), np.pad(filled, ((0, 0), (0, short)))
        return order, filled

    def observe(self, positions: IntArray) -> npt.NDArray[np.float32]:
        """``(N, K, 3, S, S)`` float32 slots."""
        s, n = 2 * self.radius + 1, len(positions)
        rows = positions[:, 0, None] + np.arange(s)  # padded coords of each window
        cols = positions[:, 1, None] + np.arange(s)
        slot, filled = self.observed(positions)
        out = np.zeros((n, self.k_obs, 3, s, s), dtype=np.float32)
        window = self.obstacles[rows[:, :, None], cols[:, None, :]]  # (N, S, S)
        out[:, :, 0] = window[:, None]
        i, k = np.nonzero(filled)
        j = slot[i, k]
        rel = positions[j] - positions[i] + self.radius
        out[i, k, 1, rel[:, 0], rel[:, 1]] = 1.0
        out[i, k, 2] = self.heuristic[j[:, None, None], rows[i][:, :, None], cols[i][:, None, :]]
        out[:, :, 0] *= filled[:, :, None, None]
        return out


class SachaPolicy(NetPolicy):
    """A :class:`SachaNet` driving the whole team; the GRU state is the policy memory.

    Args:
        net: the network.
        name: the policy's name.
    """

    def __init__(self, net: SachaNet, name: str = "sacha", threads: int | None = 1) -> None:
        super().__init__(name, SACHA_ACTIONS, threads)
        self.net = net.eval()
        self.observation = SachaObservation(net.config.radius, net.config.k_obs)

    def prepare(self, instance: Instance) -> None:
        self.observation.reset(instance)

    def decide(self, env: Env, memory: Any, previous: IntArray) -> tuple[np.ndarray, Any]:
        obs = torch.from_numpy(self.observation.observe(env.positions))
        q, hidden = self.net.team_step(obs, torch.from_numpy(env.positions), memory)
        return q.numpy(), (hidden if self.net.config.memory else None)


SACHA_NESTED = (("policy", "target_policy"), ("target_policy",), ("policy", "policy"))


def load_sacha(path: str | Path, communication: bool = False, memory: bool = True, threads: int | None = 1) -> SachaPolicy:
    """``--policy sacha:CKPT`` (``sacha:CKPT,comm=1`` for SACHA(C)): the published checkpoint or a bare state dict."""
    state = read_state_dict(path, SACHA_NESTED)
    try:
        net = SachaNet(sacha_config_from_state(state, communication, memory))
    except KeyError as exc:
        raise PolicyError(f"{path}: not a SACHA checkpoint (no key {exc})") from exc
    load_strict(net, state, str(path))
    return SachaPolicy(net, f"sacha{'c' if communication else ''}:{Path(path).name}", threads)
