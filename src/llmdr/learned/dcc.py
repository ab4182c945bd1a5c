"""The DCC network (Ma, Luo and Pan, 2021: decision causal communication) with its published parameter names.

Written from the paper and the checkpoint layout: four unpadded 3x3 convolutions (64, 128,
192, 256 channels, LeakyReLU 0.2) encode the ``(6, 9, 9)`` window to 256 features, which
with the one-hot previous action feed a GRU cell; a request and a reply round of
position-aware multi-head message passing follow, then a dueling Q head. Selective
communication: agent ``i`` talks to a neighbour ``j`` in view only if removing ``j`` from
``i``'s window changes ``i``'s greedy action. State-dict keys (defaults)::

    obs_encoder.{0,2,4,6}.{weight,bias}   (64, 6, 3, 3) (128, 64, 3, 3) (192, 128, 3, 3) (256, 192, 3, 3)
    recurrent.{weight_ih,weight_hh,bias_ih,bias_hh}   (768, 261), (768, 256), (768,), (768,)
    comm.{request_comm,reply_comm}.norm.{weight,bias}            (256,)
    comm.{request_comm,reply_comm}.position_embeddings.{weight,bias}  (16, 81), (16,)
    comm.{request_comm,reply_comm}.message_{key,value}.{weight,bias}  (128, 272), (128,)
    comm.{request_comm,reply_comm}.hidden_query.{weight,bias}    (128, 256), (128,)
    comm.{request_comm,reply_comm}.head_agg.{weight,bias}        (128, 128), (128,)
    comm.{request_comm,reply_comm}.update.{weight_ih,weight_hh,bias_ih,bias_hh}  (768, 128), (768, 256), ...
    adv.{weight,bias} (5, 256), (5,);  state.{weight,bias} (1, 256), (1,)

DCC's action order is up, down, left, right, stay (:data:`DCC_ACTIONS`); the policy wrapper
maps it to ``Action`` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from llmdr.learned.dhc import nearest_agents

DCC_ACTIONS = ("up", "down", "left", "right", "stay")


@dataclass(frozen=True)
class DccConfig:
    """DCC's sizes (defaults: the published configuration).

    Attributes:
        in_channels: observation channels (6).
        radius: observation radius (4).
        hidden_dim: GRU state size (256).
        message_dim: per-head message size (32).
        pos_embed_dim: relative-position embedding size (16).
        num_heads: message heads (4).
        selective: decision-causal selection of whom to talk to (True in DCC).
        max_comm_agents: without selection, talk to this many nearest agents in view (3).
    """

    in_channels: int = 6
    radius: int = 4
    hidden_dim: int = 256
    message_dim: int = 32
    pos_embed_dim: int = 16
    num_heads: int = 4
    selective: bool = True
    max_comm_agents: int = 3

    @property
    def encoder_dim(self) -> int:
        return 256 * (2 * self.radius - 7) ** 2


class CommLayer(nn.Module):
    """One round of messages: ``mask[i, j]`` lets agent ``i`` send to ``j``."""

    def __init__(self, config: DccConfig) -> None:
        super().__init__()
        d, m, p, h = config.hidden_dim, config.message_dim, config.pos_embed_dim, config.num_heads
        self.radius, self.num_heads, self.message_dim = config.radius, h, m
        self.norm = nn.LayerNorm(d)
        self.position_embeddings = nn.Linear((2 * config.radius + 1) ** 2, p)
        self.message_key = nn.Linear(d + p, m * h)
        self.message_value = nn.Linear(d + p, m * h)
        self.hidden_query = nn.Linear(d, m * h)
        self.head_agg = nn.Linear(m * h, m * h)
        self.update = nn.GRUCell(m * h, d)

    def _position_code(self, relative: torch.Tensor) -> torch.Tensor:
        """``(N, N, S*S)`` one-hot of ``relative[i, j] = pos_j - pos_i`` (out of view -> centre), DCC's index row + col * S."""
        r, side = self.radius, 2 * self.radius + 1
        rel = torch.where((relative.abs() > r).any(dim=2, keepdim=True), torch.zeros_like(relative), relative) + r
        return F.one_hot(rel[..., 0] + rel[..., 1] * side, side * side).float()

    def forward(self, hidden: torch.Tensor, relative: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        n = hidden.shape[0]
        h = self.norm(hidden)
        pos = self.position_embeddings(self._position_code(relative))  # (N, N, p): sender i, receiver j
        sender = torch.cat((h[:, None, :].expand(n, n, -1), pos), dim=2)
        key = self.message_key(sender).view(n, n, self.num_heads, self.message_dim)
        value = self.message_value(sender).view(n, n, self.num_heads, self.message_dim)
        query = self.hidden_query(h).view(1, n, self.num_heads, self.message_dim)
        score = (query * key).sum(dim=3, keepdim=True) / self.message_dim**0.5  # (N, N, heads, 1)
        score = score.masked_fill(~mask[:, :, None, None], torch.finfo(score.dtype).min)
        weights = torch.softmax(score, dim=0)
        message = self.head_agg((value * weights).sum(dim=0).reshape(n, -1))
        receives = mask.any(dim=0)[:, None]
        return torch.where(receives, self.update(message, hidden), hidden)


class DccComm(nn.Module):
    """Request round with the mask, reply round with its transpose."""

    def __init__(self, config: DccConfig) -> None:
        super().__init__()
        self.request_comm = CommLayer(config)
        self.reply_comm = CommLayer(config)

    def forward(self, hidden: torch.Tensor, relative: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        if not torch.jit.is_tracing() and not bool(mask.any()):  # a shortcut; traced (ONNX): the same via where
            return hidden
        hidden = self.request_comm(hidden, relative, mask)
        return self.reply_comm(hidden, relative, mask.t())


class DccNet(nn.Module):
    """DCC: ``team_step`` maps windows, previous actions, positions and hidden state to Q-values (DCC order)."""

    def __init__(self, config: DccConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or DccConfig()
        act = lambda: nn.LeakyReLU(0.2, True)  # noqa: E731
        self.obs_encoder = nn.Sequential(
            nn.Conv2d(config.in_channels, 64, 3, 1), act(),
            nn.Conv2d(64, 128, 3, 1), act(),
            nn.Conv2d(128, 192, 3, 1), act(),
            nn.Conv2d(192, 256, 3, 1), act(),
            nn.Flatten(),
        )
        self.recurrent = nn.GRUCell(config.encoder_dim + 5, config.hidden_dim)
        self.comm = DccComm(config)
        self.adv = nn.Linear(config.hidden_dim, 5)
        self.state = nn.Linear(config.hidden_dim, 1)

    def q_values(self, hidden: torch.Tensor) -> torch.Tensor:
        adv = self.adv(hidden)
        return self.state(hidden) + adv - adv.mean(dim=1, keepdim=True)

    def _selective_mask(self, obs: torch.Tensor, last: torch.Tensor, hidden: torch.Tensor | None,
                        relative: torch.Tensor, in_view: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Decision-causal mask and each agent's own new state: re-decide without each neighbour in view.

        Out-of-place ops only (gathers, a one-hot product, ``scatter``), so that it traces to ONNX.
        """
        n, r = obs.shape[0], self.config.radius
        side = 2 * r + 1
        pairs = in_view | (torch.eye(n) > 0)
        i, j = pairs.nonzero(as_tuple=True)
        rel = relative[i, j] + r  # (P, 2) j's cell in i's window (the centre for i itself)
        erase = F.one_hot(rel[:, 0] * side + rel[:, 1], side * side).view(-1, 1, side, side).float()
        seen = obs[i]
        test = torch.cat((seen[:, :1] * (1.0 - erase), seen[:, 1:]), dim=1)
        h0 = None if hidden is None else hidden[i]
        test_hidden = self.recurrent(torch.cat((self.obs_encoder(test), last[i]), dim=1), h0)
        decided = self.q_values(test_hidden).argmax(dim=1)
        actions = torch.full((n * n,), -1, dtype=torch.long).scatter(0, i * n + j, decided).view(n, n)
        alone = (i == j).nonzero(as_tuple=True)[0]  # each agent's own pair, ordered by i
        return in_view & (actions != decided[alone][:, None]), test_hidden[alone]

    def team_step(
        self, obs: torch.Tensor, last_actions: torch.Tensor, positions: torch.Tensor, hidden: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of a team.

        Args:
            obs: ``(N, 6, 9, 9)`` windows.
            last_actions: ``(N, 5)`` one-hot previous action in DCC order (zeros at the start).
            positions: ``(N, 2)`` cells.
            hidden: ``(N, hidden_dim)`` or ``None`` at the first step.

        Returns:
            ``(N, 5)`` Q-values in DCC order and the ``(N, hidden_dim)`` new state.
        """
        n = obs.shape[0]
        relative = positions[None, :, :] - positions[:, None, :]  # [i, j] = pos_j - pos_i
        in_view = (relative.abs() <= self.config.radius).all(dim=2) & ~(torch.eye(n) > 0)
        if self.config.selective:
            mask, hidden = self._selective_mask(obs, last_actions, hidden, relative, in_view)
        else:
            hidden = self.recurrent(torch.cat((self.obs_encoder(obs), last_actions), dim=1), hidden)
            mask = in_view & nearest_agents((relative**2).sum(dim=2), self.config.max_comm_agents)
        hidden = self.comm(hidden, relative, mask)
        return self.q_values(hidden), hidden


def dcc_config_from_state(state: dict[str, torch.Tensor], selective: bool = True, max_comm_agents: int = 3) -> DccConfig:
    """Sizes read off a DCC state dict."""
    pe = state["comm.request_comm.position_embeddings.weight"]
    side = round(pe.shape[1] ** 0.5)
    query = state["comm.request_comm.hidden_query.weight"]
    key = state["comm.request_comm.message_key.weight"]
    hidden = query.shape[1]
    heads_x_dim = query.shape[0]
    num_heads = 4 if heads_x_dim % 4 == 0 else 1
    return DccConfig(
        in_channels=state["obs_encoder.0.weight"].shape[1], radius=(side - 1) // 2, hidden_dim=hidden,
        message_dim=heads_x_dim // num_heads, pos_embed_dim=key.shape[1] - hidden, num_heads=num_heads,
        selective=selective, max_comm_agents=max_comm_agents,
    )
