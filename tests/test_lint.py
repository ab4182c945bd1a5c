"""ruff and mypy run as part of the test suite, so the README's one test command covers them."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_is_clean():
    if shutil.which("ruff") is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]')")
    out = _run(["ruff", "check", "src", "tests", "benchmarks"])
    assert out.returncode == 0, out.stdout + out.stderr


def test_mypy_is_clean():
    out = _run([sys.executable, "-m", "mypy"])
    if "No module named mypy" in out.stderr:
        pytest.skip("mypy is not installed (pip install -e '.[test]')")
    assert out.returncode == 0, out.stdout + out.stderr
