"""The network of llmdr's own learned policy (PyTorch; training extra only).

Three unpadded 3x3 convolutions shrink the ``(C, 2r+1, 2r+1)`` window to
``(width, 2r-5, 2r-5)``, then a two-layer MLP gives the five action logits in
``Action`` order. With the default sizes it has about 40k parameters (160 kB).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class LocalNetConfig:
    """Sizes of :class:`LocalNet`.

    Attributes:
        in_channels: observation channels ``C``.
        radius: observation radius ``r`` (at least 3).
        width: channels of the convolutions.
        hidden: units of the MLP's hidden layer.
    """

    in_channels: int
    radius: int = 4
    width: int = 32
    hidden: int = 64

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


class LocalNet(nn.Module):
    """``(N, C, S, S)`` windows -> ``(N, 5)`` logits."""

    def __init__(self, config: LocalNetConfig) -> None:
        super().__init__()
        if config.radius < 3:
            raise ValueError(f"LocalNet needs radius >= 3, got {config.radius}")
        self.config = config
        w, side = config.width, 2 * config.radius - 5
        self.encoder = nn.Sequential(
            nn.Conv2d(config.in_channels, w // 2, 3), nn.ReLU(),
            nn.Conv2d(w // 2, w, 3), nn.ReLU(),
            nn.Conv2d(w, w, 3), nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(w * side * side, config.hidden), nn.ReLU(), nn.Linear(config.hidden, 5))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))
