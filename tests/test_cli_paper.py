"""The ``cli/`` package: every command's help via ``python -m llmdr``, ``llmdr run``'s option groups,
``--paper`` and the extension flags, and ``--shield`` gone (``--method shield`` stays)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from llmdr import RunConfig
from llmdr.cli import app
from llmdr.cli.llm import LlmOptions
from llmdr.cli.options import flattened
from llmdr.cli.run import InstanceOptions, LoopOptions, OutputOptions, run

runner = CliRunner()


def parse_groups(command, args):
    """The arguments ``command`` (decorated with ``grouped``) would be called with for ``args``; nothing runs."""
    captured = {}
    probe = typer.Typer()
    probe.command()(flattened(getattr(command, "grouped_command", command), lambda **kw: captured.update(kw)))
    typer.main.get_command(probe).main(args, standalone_mode=False)
    return captured
MAP = "type octile\nheight 4\nwidth 6\nmap\n......\n.@..@.\n.@..@.\n......\n"
COMMANDS = ["run", "validate", "version", "bench", "report", "render", "train", "llm", "llm check", "llm fake-server",
            "pogema", "pogema export", "convert", "convert primal"]


def test_every_command_has_help_through_python_m_llmdr() -> None:
    procs = {c: subprocess.Popen([sys.executable, "-m", "llmdr", *c.split(), "--help"], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for c in ["", *COMMANDS]}
    helps = {}
    for command, proc in procs.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, (command, err)
        assert out.startswith(f"Usage: python -m llmdr {command}".rstrip() + " "), (command, out)
        helps[command] = out
    listed = [line.split()[0] for line in helps[""].split("Commands:")[1].splitlines() if line.strip()]
    assert sorted(listed) == sorted(c for c in COMMANDS if " " not in c)
    assert "--paper" in helps["run"] and "--no-early-replan" in helps["run"] and "--shield" not in helps["run"]


def test_run_flags_are_parsed_into_the_option_groups(tmp_path: Path) -> None:
    args = ["--map", str(tmp_path / "m.map"), "--agents", "5", "--seed", "3", "--method", "llmdr", "--paper",
            "--early-replan", "--resolve-steps", "8", "--detector", "llm", "--model", "m", "--no-cache",
            "--no-llm-preflight", "--llm-timeout", "2.5", "--out", str(tmp_path / "r.json")]
    got = parse_groups(run, args)
    assert got == {
        "instance": InstanceOptions(map_file=tmp_path / "m.map", agents=5, seed=3),
        "loop": LoopOptions(method="llmdr", detector="llm", paper=True, early_replan=True, resolve_steps=8),
        "llm": LlmOptions(model="m", cache=False, llm_timeout=2.5, llm_preflight=False),
        "output": OutputOptions(out=tmp_path / "r.json"),
    }
    assert got["llm"].settings() == {"model": "m", "cache": False, "timeout": 2.5, "preflight": False}
    [cfg] = got["loop"].configs(3, "rules")
    assert cfg == RunConfig.paper(method="llmdr", policy="learned", seed=3, early_replan=True, resolve_steps=8)
    assert cfg.extensions == ("early_replan", "resolve_steps")
    plain = parse_groups(run, [])["loop"]
    assert [c.method for c in plain.configs(0, "rules")] == ["base", "llmdr"]
    assert plain.configs(0, "rules")[1] == RunConfig(policy="learned")  # without --paper the defaults stand


def test_run_paper_records_the_papers_loop_and_validates(tmp_path: Path) -> None:
    (tmp_path / "m.map").write_text(MAP)
    out = tmp_path / "f.json"
    res = runner.invoke(app, ["run", "--paper", "--policy", "greedy", "--method", "llmdr", "--map",
                              str(tmp_path / "m.map"), "--agents", "6", "--out", str(out)])
    assert res.exit_code == 0, res.output
    config = json.loads(out.read_text())["config"]
    assert config["early_replan"] is False and config["resolve_steps"] == config["plan_length"] == 16
    assert config["block_cost"] == 0.0 and config["escalate"] is False
    val = runner.invoke(app, ["validate", str(out)])
    assert val.exit_code == 0 and val.output.startswith("valid: 6 agents"), val.output
    assert "│ greedy+llmdr(paper) " in res.output


def test_one_extension_on_top_of_the_paper(tmp_path: Path) -> None:
    (tmp_path / "m.map").write_text(MAP)
    out = tmp_path / "f.json"
    res = runner.invoke(app, ["run", "--paper", "--escalate", "--memory", "12", "--policy", "greedy", "--method",
                              "llmdr", "--map", str(tmp_path / "m.map"), "--agents", "4", "--out", str(out)])
    assert res.exit_code == 0, res.output
    config = json.loads(out.read_text())["config"]
    assert (config["escalate"], config["memory"], config["early_replan"], config["block_cost"]) == (True, 12, False, 0.0)
    assert "│ greedy+llmdr(escalate) " in res.output


@pytest.mark.parametrize(("args", "message"), [
    (["--shield", "pibt"], "No such option: --shield"),
    (["--resolve-steps", "0"], "Invalid value for '--resolve-steps'"),
    (["--plan-length", "2"], "error: plan_length (2) must be >= detection_window (4)"),
    (["--model", "m", "--no-llm-preflight"], "error: --model, --llm-preflight need --detector llm"),
])
def test_bad_run_options_stop_before_anything_runs(args: list[str], message: str) -> None:
    res = runner.invoke(app, ["run", "--method", "pibt", "--agents", "3", *args])
    assert res.exit_code == 2 and message in res.output, res.output
    assert "│" not in res.output  # no results table


def test_method_shield_runs_the_policy_through_pibt() -> None:
    res = runner.invoke(app, ["run", "--method", "shield", "--policy", "greedy", "--agents", "3"])
    assert res.exit_code == 0, res.output
    assert "greedy+shield" in res.output
