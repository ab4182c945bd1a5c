"""Helpers of the benchmark tests: tiny instance sets and test policies (importable as
``python:bench_helpers:FACTORY`` policy specs, also from a subprocess or a Ray worker)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from llmdr.env import Env
from llmdr.generators import random_instance
from llmdr.grid import Grid
from llmdr.instance import Instance
from llmdr.policies import GreedyPolicy

ROWS = [
    "........",
    "...@@...",
    "........",
    ".@....@.",
    ".@....@.",
    "........",
    "...@@...",
    "........",
]


def write_set(folder: Path, name: str, num_agents: int, count: int, max_steps: int = 64, seed: int = 0) -> Path:
    """A set file in the shared format (``grid`` per instance) with ``count`` random instances."""
    grid = Grid.from_rows(ROWS, name=name)
    instances = []
    for i in range(count):
        inst = random_instance(grid, num_agents, seed=seed + i, max_steps=max_steps)
        instances.append({"grid": ROWS, "starts": inst.starts.tolist(), "goals": inst.goals.tolist()})
    path = folder / f"{name}.json"
    path.write_text(json.dumps({"name": name, "num_agents": num_agents, "max_steps": max_steps, "instances": instances}))
    return path


def tiny_sets(folder: Path, count: int = 3) -> list[Path]:
    """Two sets, ``tiny_3agents`` and ``tiny_6agents``, of ``count`` instances each."""
    return [write_set(folder, "tiny_3agents", 3, count), write_set(folder, "tiny_6agents", 6, count, seed=100)]


class FailingPolicy(GreedyPolicy):
    """The greedy policy, raising on every instance whose index is 1."""

    def reset(self, instance: Instance) -> None:
        if instance.name.endswith("#1"):
            raise RuntimeError(f"boom on {instance.name}")


class SlowPolicy(GreedyPolicy):
    """The greedy policy, sleeping 50 ms per episode."""

    def reset(self, instance: Instance) -> None:
        time.sleep(0.05)

    def action_probs(self, env: Env) -> Any:
        return super().action_probs(env)


def failing() -> FailingPolicy:
    return FailingPolicy()


def slow() -> SlowPolicy:
    return SlowPolicy()
