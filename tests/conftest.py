"""Shared fixtures: the data directory (tests that need it skip when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def _data_dir() -> Path | None:
    env = os.environ.get("LLMDR_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "shared" / "benchmarks")
    for c in candidates:
        if (c / "maps").is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared benchmark data; skips the test with a clear reason when it is absent."""
    found = _data_dir()
    if found is None:
        pytest.skip("benchmark data not found: set LLMDR_DATA to the shared benchmarks directory")
    return found
