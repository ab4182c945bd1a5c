"""The DHC network (Ma, Luo and Ma, ICRA 2021) with the parameter names of its published ``model.py``.

Written from the paper and the checkpoint layout: a CNN encoder of the ``(6, 9, 9)`` window
(a 3x3 convolution, three residual blocks, a 1x1 convolution to 16 channels), a GRU cell,
multi-head attention over the neighbours in view (the same attention and GRU update applied
``num_layers`` times) and a dueling Q head. State-dict keys (with the defaults)::

    obs_encoder.0.{weight,bias}            (128, 6, 3, 3), (128,)
    obs_encoder.{2,3,4}.block{1,2}.{weight,bias}  (128, 128, 3, 3), (128,)
    obs_encoder.5.{weight,bias}            (16, 128, 1, 1), (16,)
    recurrent.{weight_ih,weight_hh,bias_ih,bias_hh}  (768, 784), (768, 256), (768,), (768,)
    comm.self_attn.W_{Q,K,V}.{weight,bias}  (128, 256), (128,)
    comm.self_attn.W_O.weight              (64, 128)
    comm.update_cell.{weight_ih,weight_hh,bias_ih,bias_hh}  (768, 64), (768, 256), (768,), (768,)
    adv.{weight,bias} (5, 256), (5,);  state.{weight,bias} (1, 256), (1,)

Actions are in ``Action`` order (stay, up, down, left, right), as in DHC.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class DhcConfig:
    """DHC's sizes (defaults: the published configuration).

    Attributes:
        in_channels: observation channels (6).
        radius: observation radius (4: a 9x9 window).
        cnn_channel: channels of the encoder (128).
        hidden_dim: GRU state size (256).
        comm_dim: attention output size per head (64).
        num_heads: attention heads (2).
        num_layers: communication rounds (2).
        max_comm_agents: an agent attends to at most this many nearest agents in view, itself included (3).
    """

    in_channels: int = 6
    radius: int = 4
    cnn_channel: int = 128
    hidden_dim: int = 256
    comm_dim: int = 64
    num_heads: int = 2
    num_layers: int = 2
    max_comm_agents: int = 3

    @property
    def latent_dim(self) -> int:
        return 16 * (2 * self.radius - 1) ** 2


class ResBlock(nn.Module):
    """Two 3x3 convolutions with a skip connection."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.block1 = nn.Conv2d(channels, channels, 3, 1, 1)
        self.block2 = nn.Conv2d(channels, channels, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.block2(F.relu(self.block1(x))) + x)


class MultiHeadAttention(nn.Module):
    """Masked multi-head attention among the agents of one team: ``(N, D)`` -> ``(N, comm_dim)``."""

    def __init__(self, input_dim: int, output_dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads, self.output_dim = num_heads, output_dim
        self.W_Q = nn.Linear(input_dim, output_dim * num_heads)
        self.W_K = nn.Linear(input_dim, output_dim * num_heads)
        self.W_V = nn.Linear(input_dim, output_dim * num_heads)
        self.W_O = nn.Linear(output_dim * num_heads, output_dim, bias=False)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``x`` ``(N, D)``; ``mask`` ``(N, N)`` bool, ``mask[i, j]``: agent ``i`` attends to ``j``."""
        n = x.shape[0]
        q, k, v = (w(x).view(n, self.num_heads, self.output_dim).transpose(0, 1) for w in (self.W_Q, self.W_K, self.W_V))
        scores = q @ k.transpose(1, 2) / self.output_dim**0.5  # (heads, N, N)
        scores = scores.masked_fill(~mask.unsqueeze(0), -1e9)
        context = torch.softmax(scores, dim=-1) @ v  # (heads, N, d)
        return self.W_O(context.transpose(0, 1).reshape(n, -1))


class DhcComm(nn.Module):
    """DHC's communication block: attention, then a GRU update of agents that have a neighbour."""

    def __init__(self, config: DhcConfig) -> None:
        super().__init__()
        self.num_layers = config.num_layers
        self.self_attn = MultiHeadAttention(config.hidden_dim, config.comm_dim, config.num_heads)
        self.update_cell = nn.GRUCell(config.comm_dim, config.hidden_dim)

    def forward(self, hidden: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        update = mask.sum(dim=1) > 1  # someone besides itself
        if not torch.jit.is_tracing() and not bool(update.any()):  # a shortcut; traced (ONNX): the same via where
            return hidden
        for _ in range(self.num_layers):
            info = self.self_attn(hidden, mask)
            hidden = torch.where(update[:, None], self.update_cell(info, hidden), hidden)
        return hidden


def dhc_comm_mask(positions: torch.Tensor, radius: int, max_agents: int) -> torch.Tensor:
    """``(N, N)`` bool: ``j`` in ``i``'s view and among its ``max_agents`` nearest (itself included).

    Args:
        positions: ``(N, 2)`` cells.
    """
    diff = (positions[:, None, :] - positions[None, :, :]).abs()
    in_view = (diff <= radius).all(dim=2)
    return in_view & nearest_agents((diff**2).sum(dim=2), max_agents)


def nearest_agents(dist: torch.Tensor, k: int) -> torch.Tensor:
    """``(N, N)`` bool: each row's ``k`` smallest integer distances, ties to the lower index (a stable argsort).

    Written with out-of-place ops only (``topk``, ``scatter``) so that the ONNX exporter traces it for any
    ``N``: the keys ``dist * N + j`` are unique, and ``k`` padding columns make ``k > N`` harmless.

    Args:
        dist: ``(N, N)`` non-negative integer distances (int64).
        k: how many per row.
    """
    n = dist.shape[0]
    key = dist.long() * n + torch.arange(n)[None, :]
    big = torch.full((n, k), torch.iinfo(torch.int64).max, dtype=torch.long)
    chosen = torch.topk(torch.cat((key, big), dim=1), k, dim=1, largest=False).indices
    marks = torch.zeros((n, n + k), dtype=torch.float32).scatter(1, chosen, torch.ones((n, k), dtype=torch.float32))
    return marks[:, :n] > 0


class DhcNet(nn.Module):
    """DHC: ``team_step`` maps a team's windows, positions and hidden state to Q-values and the new state."""

    def __init__(self, config: DhcConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or DhcConfig()
        c = config.cnn_channel
        self.obs_encoder = nn.Sequential(
            nn.Conv2d(config.in_channels, c, 3, 1), nn.ReLU(True),
            ResBlock(c), ResBlock(c), ResBlock(c),
            nn.Conv2d(c, 16, 1, 1), nn.ReLU(True),
            nn.Flatten(),
        )
        self.recurrent = nn.GRUCell(config.latent_dim, config.hidden_dim)
        self.comm = DhcComm(config)
        self.adv = nn.Linear(config.hidden_dim, 5)
        self.state = nn.Linear(config.hidden_dim, 1)

    def team_step(
        self, obs: torch.Tensor, positions: torch.Tensor, hidden: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of a team.

        Args:
            obs: ``(N, 6, 9, 9)`` windows.
            positions: ``(N, 2)`` cells (for the communication mask).
            hidden: ``(N, hidden_dim)`` or ``None`` at the first step.

        Returns:
            ``(N, 5)`` Q-values in ``Action`` order and the ``(N, hidden_dim)`` new state.
        """
        latent = self.obs_encoder(obs)
        hidden = self.recurrent(latent, hidden)
        mask = dhc_comm_mask(positions, self.config.radius, self.config.max_comm_agents)
        hidden = self.comm(hidden, mask)
        adv = self.adv(hidden)
        return self.state(hidden) + adv - adv.mean(dim=1, keepdim=True), hidden


def dhc_config_from_state(state: dict[str, torch.Tensor], max_comm_agents: int = 3, num_layers: int = 2) -> DhcConfig:
    """Sizes read off a DHC state dict (``max_comm_agents`` and ``num_layers`` leave no trace in it)."""
    conv = state["obs_encoder.0.weight"]
    latent = state["recurrent.weight_ih"].shape[1]
    side = round((latent / 16) ** 0.5)
    comm_dim = state["comm.self_attn.W_O.weight"].shape[0]
    return DhcConfig(
        in_channels=conv.shape[1], radius=(side + 1) // 2, cnn_channel=conv.shape[0],
        hidden_dim=state["recurrent.weight_hh"].shape[1], comm_dim=comm_dim,
        num_heads=state["comm.self_attn.W_Q.weight"].shape[0] // comm_dim,
        num_layers=num_layers, max_comm_agents=max_comm_agents,
    )
