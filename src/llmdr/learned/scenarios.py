"""Training and validation instances: random maps and warehouse layouts, 4-64 agents."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llmdr.errors import InstanceError
from llmdr.generators import random_instance, random_map, warehouse_map
from llmdr.grid import Grid
from llmdr.instance import Instance

TEAM_SIZES = (4, 8, 16, 32, 48, 64)


@dataclass(frozen=True)
class ScenarioConfig:
    """The distribution of training instances.

    Attributes:
        min_size: smallest random-map side.
        max_size: largest random-map side.
        max_density: random maps' obstacle density is uniform in ``[0, max_density]``.
        warehouse_share: probability of a warehouse layout instead of a random map.
        team_sizes: numbers of agents, drawn uniformly.
        max_steps: step limit of a training episode.
    """

    min_size: int = 20
    max_size: int = 64
    max_density: float = 0.3
    warehouse_share: float = 0.5
    team_sizes: tuple[int, ...] = TEAM_SIZES
    max_steps: int = 256


def random_warehouse(rng: np.random.Generator) -> Grid:
    """A warehouse layout with random shelf counts and sizes (the paper's 10-20-10-2-1 among them)."""
    if rng.random() < 0.3:
        return warehouse_map("warehouse-10-20-10-2-1")
    cols, rows = int(rng.integers(2, 11)), int(rng.integers(3, 21))
    shelf_w, shelf_h, gap = int(rng.integers(3, 11)), int(rng.integers(1, 3)), int(rng.integers(1, 3))
    return warehouse_map(f"warehouse-{cols}-{rows}-{shelf_w}-{shelf_h}-{gap}")


def sample_grid(rng: np.random.Generator, config: ScenarioConfig) -> Grid:
    """One training map: a random map or a warehouse layout."""
    if rng.random() < config.warehouse_share:
        return random_warehouse(rng)
    h, w = (int(v) for v in rng.integers(config.min_size, config.max_size + 1, size=2))
    return random_map(h, w, float(rng.uniform(0.0, config.max_density)), seed=int(rng.integers(1 << 31)))


def sample_instance(rng: np.random.Generator, config: ScenarioConfig | None = None) -> Instance:
    """One training instance; retries on maps too small or too fragmented for the team."""
    config = config or ScenarioConfig()
    for _ in range(20):
        grid = sample_grid(rng, config)
        n = int(rng.choice(config.team_sizes))
        n = min(n, int((~grid.obstacles).sum()) // 4)
        if n < 1:
            continue
        try:
            return random_instance(grid, n, seed=int(rng.integers(1 << 31)), max_steps=config.max_steps)
        except InstanceError:
            continue
    raise InstanceError("could not sample a training instance in 20 tries")


def validation_instances(seed: int = 12345, per_setting: int = 4, tiny: bool = False) -> list[Instance]:
    """A fixed validation set: the paper's warehouse with 8/16/32 agents and 32x32 random maps with 16/32.

    ``tiny=True`` gives ``per_setting`` 12x12 random maps with 4 agents instead (smoke tests).
    """
    rng = np.random.default_rng(seed)
    out: list[Instance] = []
    if tiny:
        return [random_instance(random_map(12, 12, 0.1, seed=i), 4, seed=i, max_steps=48, name=f"val-tiny-{i}")
                for i in range(per_setting)]
    wh = warehouse_map("warehouse-10-20-10-2-1")
    for n in (8, 16, 32):
        out += [random_instance(wh, n, seed=int(rng.integers(1 << 31)), max_steps=512, name=f"val-warehouse-{n}a-{i}") for i in range(per_setting)]
    for n in (16, 32):
        for i in range(per_setting):
            grid = random_map(32, 32, 0.1, seed=int(rng.integers(1 << 31)))
            out.append(random_instance(grid, n, seed=int(rng.integers(1 << 31)), max_steps=256, name=f"val-random32-{n}a-{i}"))
    return out
