"""``llmdr run``: seeds as given, options checked before the first episode, one error line for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llmdr.cli import app

runner = CliRunner()
MAP = "type octile\nheight 3\nwidth 5\nmap\n.....\n.@.@.\n.....\n"
FAST = ["--method", "pibt", "--agents", "3"]  # the demo map, three agents, no policy: well under a second


def invoke(*args: str):
    return runner.invoke(app, ["run", *args])


def error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("error:")]


def test_seed_zero_means_zero_and_the_default_is_documented(tmp_path: Path) -> None:
    docs = {}
    for label, extra in (("default", []), ("zero", ["--seed", "0"]), ("five", ["--seed", "5"])):
        out = tmp_path / f"{label}.json"
        res = invoke(*FAST, *extra, "--out", str(out))
        assert res.exit_code == 0, res.output
        docs[label] = json.loads(out.read_text())
    assert docs["default"]["instance"] == "demo-warehouse-3a-s7" and docs["default"]["config"]["seed"] == 0
    assert docs["zero"]["instance"] == "demo-warehouse-3a-s0" and docs["zero"]["config"]["seed"] == 0
    assert docs["five"]["instance"] == "demo-warehouse-3a-s5" and docs["five"]["config"]["seed"] == 5
    assert docs["zero"]["starts"] != docs["default"]["starts"]
    assert "default: 0, and the demo instance is drawn with seed 7" in " ".join(invoke("--help").output.lower().split())


@pytest.mark.parametrize("agents", ["0", "-1"])
def test_agents_must_be_at_least_one(agents: str) -> None:
    res = invoke("--agents", agents, "--method", "pibt")
    assert res.exit_code == 2
    assert "Invalid value for '--agents': Input should be greater than or equal to 1" in res.output
    assert "│" not in res.output  # no episode ran


def test_more_agents_than_free_cells_is_one_error_line(tmp_path: Path) -> None:
    (tmp_path / "m.map").write_text(MAP)
    res = invoke("--map", str(tmp_path / "m.map"), "--agents", "14", "--method", "pibt")
    assert res.exit_code == 2
    assert res.output == "error: m: 14 agents but only 13 free cells\n"


def test_scen_needs_map(tmp_path: Path) -> None:
    (tmp_path / "m.scen").write_text("version 1\n0\tm.map\t5\t3\t0\t0\t4\t2\t6\n")
    res = invoke("--scen", str(tmp_path / "m.scen"), "--method", "pibt")
    assert res.exit_code == 2
    assert "--scen needs --map" in res.output


@pytest.mark.parametrize(
    ("option", "name", "message"),
    [
        ("--out", "dir.json", "is a directory; give a file name"),
        ("--out", "run.txt", "unsupported suffix '.txt'; use one of .json"),
        ("--out", "afile/run.json", "afile is not a directory"),
        ("--render", "run.jpg", "unsupported suffix '.jpg'; use one of .svg, .gif, .png, .html"),
        ("--render", "afile/x.svg", "afile is not a directory"),
    ],
)
def test_output_paths_are_checked_before_the_first_episode(tmp_path: Path, option: str, name: str, message: str) -> None:
    (tmp_path / "dir.json").mkdir()
    (tmp_path / "afile").write_text("")
    res = invoke(*FAST, option, str(tmp_path / name))
    assert res.exit_code == 2
    [line] = error_lines(res.output)
    assert message in line and option in line
    assert "│" not in res.output  # no results table: nothing ran


def test_a_broken_python_policy_is_one_error_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "cli_broken_policy.py").write_text(
        "import numpy as np\nfrom llmdr import GreedyPolicy\n"
        "class Nan(GreedyPolicy):\n    name = 'nan-policy'\n"
        "    def action_probs(self, env):\n        return np.full((env.num_agents, 5), np.nan)\n"
        "def make():\n    return Nan()\n"
        "def fails():\n    raise ImportError('weights missing')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    for factory, message in (("make", "policy 'nan-policy': step 0: NaN or infinite probabilities"),
                             ("fails", "the factory raised ImportError: weights missing")):
        res = invoke("--agents", "3", "--policy", f"python:cli_broken_policy:{factory}")
        assert res.exit_code == 2, res.output
        [line] = error_lines(res.output)
        assert message in line
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1


def test_a_step_limit_below_the_lower_bound_is_one_warning_line(tmp_path: Path) -> None:
    (tmp_path / "m.map").write_text(MAP)
    (tmp_path / "m.scen").write_text("version 1\n0\tm.map\t5\t3\t0\t0\t4\t2\t6\n")
    res = invoke("--map", str(tmp_path / "m.map"), "--scen", str(tmp_path / "m.scen"), "--policy", "greedy",
                 "--max-steps", "2")
    assert res.exit_code == 0, res.output
    warnings = [line for line in res.output.splitlines() if line.startswith("warning:")]
    assert warnings == ["warning: m:1: the makespan lower bound 6 exceeds max_steps 2; no method can succeed (raise --max-steps)"]
    ok = invoke("--map", str(tmp_path / "m.map"), "--scen", str(tmp_path / "m.scen"), "--policy", "greedy")
    assert ok.exit_code == 0 and "warning:" not in ok.output
