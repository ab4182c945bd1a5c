"""The CLI: the default run, instance options, validate, and clear errors."""

import json

from typer.testing import CliRunner

from llmdr.cli import app

runner = CliRunner()


def test_default_run_shows_base_failing_and_llmdr_succeeding(tmp_path):
    out = tmp_path / "run.json"
    res = runner.invoke(app, ["run", "--policy", "greedy", "--out", str(out)])
    assert res.exit_code == 0, res.output
    rows = [line for line in res.output.splitlines() if line.startswith("│")]
    assert len(rows) == 2
    cells = [c.strip() for c in rows[0].strip("│").split("│")]
    assert cells[1] == "no" and cells[3] == "512"
    assert "yes" in rows[1]
    doc = json.loads(out.read_text())
    assert doc["success"] is True and doc["config"]["method"] == "llmdr"
    val = runner.invoke(app, ["validate", str(out)])
    assert val.exit_code == 0 and "valid" in val.output


def test_validate_reports_a_broken_trajectory(tmp_path):
    doc = {"format": "llmdr-trajectory/1", "instance": "t", "grid": ["..."], "starts": [[0, 0], [0, 2]],
           "goals": [[0, 1], [0, 0]], "paths": [[[0, 0], [0, 1]], [[0, 2], [0, 1]]], "success": False, "steps": 1,
           "max_steps": 1, "config": {}, "result": {}, "events": []}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 1
    assert "agents [0, 1] share cell [0, 1] at step 1" in res.output


def test_map_and_scen_options(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 3\nwidth 3\nmap\n...\n.@.\n...\n")
    (tmp_path / "m.scen").write_text("version 1\n0\tm.map\t3\t3\t0\t0\t2\t2\t4\n0\tm.map\t3\t3\t2\t2\t0\t0\t4\n")
    res = runner.invoke(app, ["run", "--map", str(tmp_path / "m.map"), "--scen", str(tmp_path / "m.scen"),
                              "--agents", "2", "--method", "pibt", "--policy", "greedy"])
    assert res.exit_code == 0, res.output
    assert "pibt" in res.output and "yes" in res.output


def test_bad_input_is_a_clear_error_not_a_trace(tmp_path):
    (tmp_path / "bad.map").write_text("type octile\nheight 1\nwidth 2\nmap\n.X\n")
    res = runner.invoke(app, ["run", "--map", str(tmp_path / "bad.map"), "--policy", "greedy"])
    assert res.exit_code == 2
    assert "unknown map character 'X'" in res.output
    assert "Traceback" not in res.output


def test_shared_instance_option(data_dir):
    res = runner.invoke(app, ["run", "--instances", "paper100/warehouse_4agents", "--index", "2",
                              "--data", str(data_dir), "--policy", "greedy", "--method", "llmdr"])
    assert res.exit_code == 0, res.output
    assert "warehouse_4agents#2" in res.output


def test_text_is_printed_literally_never_as_markup(tmp_path):
    """Install hints keep their extras, and a path or reply with [/x] neither vanishes nor crashes."""
    for command in (["report", "--help"], ["bench", "--help"], ["llm", "check", "--help"], ["train", "--help"]):
        out = runner.invoke(app, command).output
        assert "\\[" not in out and "pip install 'llmdr'" not in out, (command, out)
    assert "llmdr[plot]" in runner.invoke(app, ["report", "--help"]).output.replace("\n", "")
    (tmp_path / "[bold]run.json").write_text("not json")
    for weird in (tmp_path / "[bold]run.json", tmp_path / "[" / "x][bold]run.json"):  # the second holds "[/x]"
        res = runner.invoke(app, ["validate", str(weird)])
        assert res.exit_code == 1 and res.output.startswith("invalid:"), res.output
        assert str(weird) in res.output.replace("\n", "")
