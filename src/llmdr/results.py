"""Run configuration, per-episode results and the trajectory file.

Trajectory JSON (``llmdr run --out run.json``)::

    {"format": "llmdr-trajectory/1", "instance": str, "grid": [rows of . and @],
     "starts": [[r, c]], "goals": [[r, c]], "paths": [[[r, c] per step 0..T] per agent],
     "success": bool, "steps": T, "max_steps": int, "config": {RunConfig},
     "result": {EpisodeResult}, "events": [{"step", "loop", "candidates", "groups",
     "roles", "decided_by", "resolved_steps", "info"}]}
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from llmdr.types import IntArray

METHODS = ("base", "llmdr", "shield", "pibt")
TRAJECTORY_FORMAT = "llmdr-trajectory/1"


@dataclass(frozen=True)
class RunConfig:
    """Every setting that decides an episode's outcome; recorded in every output.

    Attributes:
        method: ``base`` (policy alone), ``llmdr``, ``shield`` (PIBT over the policy every
            step) or ``pibt`` (plain PIBT, no policy).
        policy: the policy spec, e.g. ``greedy`` or ``greedy:noise=0.1``.
        detector: the detector spec, e.g. ``rules`` or ``none``.
        detection_window: DWL, actions per detection window (>= 1).
        plan_length: EPL, steps per execution plan (>= detection_window).
        seed: seed of every random choice.
        max_steps: step limit; ``None`` takes the instance's.
        early_replan: cut an accepted plan at the onset of a new stall and detect again
            from there (our extension; ``False`` executes whole plans as the paper does).
        resolve_steps: strategized-PIBT steps per resolution, at most ``plan_length``
            (our extension: shorter resolutions waste fewer steps with agents yielding;
            ``None`` runs ``plan_length`` steps as the paper does).
    """

    method: str = "llmdr"
    policy: str = "greedy"
    detector: str = "rules"
    detection_window: int = 4
    plan_length: int = 16
    seed: int = 0
    max_steps: int | None = None
    early_replan: bool = True
    resolve_steps: int | None = 4

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.detection_window < 1:
            raise ValueError(f"detection_window must be >= 1, got {self.detection_window}")
        if self.plan_length < self.detection_window:
            raise ValueError(f"plan_length ({self.plan_length}) must be >= detection_window ({self.detection_window})")
        if self.resolve_steps is not None and self.resolve_steps < 1:
            raise ValueError(f"resolve_steps must be >= 1 or None, got {self.resolve_steps}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be positive, got {self.max_steps}")

    @property
    def resolution_length(self) -> int:
        """Steps of strategized PIBT per resolution."""
        return min(self.plan_length, self.resolve_steps or self.plan_length)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def paper(cls, **overrides: Any) -> RunConfig:
        """The paper's LLMDR loop: whole plans executed, ``plan_length``-step resolutions."""
        return cls(**{"early_replan": False, "resolve_steps": None, **overrides})

    def digest(self) -> str:
        """A short stable hash of the configuration."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]


@dataclass(frozen=True)
class EpisodeResult:
    """The metrics of one episode. ``steps`` is EL: the success step, or ``max_steps``."""

    instance: str
    num_agents: int
    success: bool
    steps: int
    sum_of_costs: int
    makespan: int | None
    lower_bound: int
    detection_loops: int = 0
    deadlocks: int = 0
    agents_involved: int = 0
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def sum_of_costs(paths: IntArray, goals: IntArray) -> int:
    """Sum over agents of the step after which each stays on its goal to the end.

    Args:
        paths: ``(num_agents, T + 1, 2)``; goals: ``(num_agents, 2)``.
    """
    off = (paths != goals[:, None, :]).any(axis=2)  # (N, T+1)
    t1 = off.shape[1]
    last_off = np.where(off.any(axis=1), t1 - 1 - np.argmax(off[:, ::-1], axis=1), -1)
    return int((last_off + 1).sum())


@dataclass
class Trajectory:
    """An episode's full record: enough to validate, render and re-score it."""

    instance: str
    grid: list[str]
    starts: list[list[int]]
    goals: list[list[int]]
    paths: list[list[list[int]]]
    success: bool
    steps: int
    max_steps: int
    config: dict[str, Any]
    result: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"format": TRAJECTORY_FORMAT, **asdict(self)}

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), separators=(",", ":")))
        return p

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        doc = json.loads(Path(path).read_text())
        doc.pop("format", None)
        return cls(**doc)
