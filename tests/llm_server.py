"""Helpers of the LLM tests: the localhost endpoint, tiny deadlock maps, fast settings.

The endpoint itself is :class:`llmdr.llm.fake_server.FakeServer` (a real ``http.server``
on 127.0.0.1; the library ships it so that benchmarks and dry runs can use it too).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from llmdr import Grid, Instance, RunConfig, make_instance, run_episode, validate_paths
from llmdr.detection import Detection, DetectionWindow, RuleDetector
from llmdr.llm import LLMSettings, build_detector
from llmdr.llm.fake_server import FakeServer, Reply, rules_oracle
from llmdr.runner import Episode

__all__ = ["FakeServer", "Reply", "rules_oracle"]

SECRET = "sk-llmdr-test-SECRET-7f3a9c1e55"


def swap_3x3() -> Instance:
    """Two agents swapping along the top row of a 3x3 room: greedy alone never solves it;
    the rule engine finds a deadlock in both of its windows (``[1]`` then ``[0, 1]``, leader)."""
    return make_instance(Grid.from_rows(["...", "...", "..."]), [[0, 0], [0, 2]], [[0, 2], [0, 0]], max_steps=64, name="swap3x3")


def pocket_corridor() -> Instance:
    """A corridor with one side pocket; windows alternate: no deadlock, deadlock (radiation)."""
    return make_instance(Grid.from_rows(["........", "@@@@.@@@"]), [[0, 0], [0, 7]], [[0, 7], [0, 0]], max_steps=96, name="pocket8")


def fast_settings(server: FakeServer, tmp_path: Path, **changes: Any) -> LLMSettings:
    """Settings for the test endpoint: small timeouts and backoff, cache and trace in ``tmp_path``."""
    base: dict[str, Any] = {
        "model": "test-model", "base_url": server.url, "timeout": 0.5, "max_retries": 2, "base_delay": 0.01,
        "max_delay": 0.05, "cache_dir": str(tmp_path / "cache"), "trace": str(tmp_path / "trace.jsonl"),
    }
    return LLMSettings(**{**base, **changes})


def run_llm(instance: Instance, settings: LLMSettings) -> Episode:
    """One LLMDR episode with the LLM detector of ``settings``, validated."""
    detector = build_detector(settings)
    try:
        episode = run_episode(instance, RunConfig(method="llmdr", detector=detector.spec), detector=detector)
    finally:
        detector.close()
    check_valid(instance, episode)
    return episode


def check_valid(instance: Instance, episode: Episode) -> None:
    t = episode.trajectory
    validate_paths(instance.grid, instance.starts, instance.goals, t.paths, t.success, t.steps)


class RecordingRules(RuleDetector):
    """The rule engine, keeping every window and answer."""

    def __init__(self) -> None:
        self.windows: list[DetectionWindow] = []
        self.answers: list[Detection] = []

    def detect(self, window: DetectionWindow) -> Detection:
        det = super().detect(window)
        self.windows.append(window)
        self.answers.append(det)
        return det
