"""SVG stills and animations, the HTML viewer's page, the trace reader and ``llmdr render``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llmdr.cli import app
from llmdr.render import (
    RenderOptions,
    full_view,
    make_view,
    mentioned_agents,
    read_trace,
    render_document,
    render_file,
    scene_from_dict,
    window_view,
)
from llmdr.render.frames import label_px
from llmdr.render.html import match_call, viewer_data, viewer_html
from llmdr.render.svg import svg_animation, svg_step
from llmdr.render.trace import line_subject, parse_groups, trace_call
from test_render_scene import tiny_doc, trace_records, write_trace

SVG = "{http://www.w3.org/2000/svg}"


def agents_of(root: ET.Element) -> list[ET.Element]:
    return [g for g in root.iter(f"{SVG}g") if g.get("class") == "agent"]


def test_svg_still_has_one_element_per_agent_with_roles_and_arrivals():
    scene = scene_from_dict(tiny_doc())
    root = ET.fromstring(svg_step(scene, full_view(scene), 2))
    agents = agents_of(root)
    assert [a.get("data-agent") for a in agents] == ["0", "1", "2"]
    badges = [next(c for c in a if c.get("class") == "badge").get("stroke") for a in agents]
    assert badges == ["#f5a700", "#3c5ac8", "none"]  # lead, yield, free
    squares = [next(c for c in a if c.get("class") == "arrived").get("display") for a in agents]
    assert squares == ["none", "none", "inline"]  # only agent 2 is on its goal
    assert len([r for r in root.iter(f"{SVG}rect") if r.get("class") == "goal"]) == 3
    assert len([r for r in root.iter(f"{SVG}rect") if r.get("class") == "group"]) == 1
    assert root.find(f".//{SVG}text[@class='caption']").text == "step 2/5 · loop 1 · llm · 1 group"
    assert agents[1].get("transform") == "translate(140 122)"  # (1, 3): 40 px cells under a 62 px header


def test_svg_animation_moves_the_same_agent_elements():
    scene = scene_from_dict(tiny_doc())
    root = ET.fromstring(svg_animation(scene, full_view(scene), fps=5))
    agents = agents_of(root)
    assert len(agents) == 3
    motions = [a.find(f"{SVG}animateTransform") for a in agents]
    assert motions[0] is not None and motions[1] is not None and motions[2] is None  # agent 2 never moves
    assert len(motions[0].get("values").split(";")) == len(motions[0].get("keyTimes").split(";"))
    captions = [t for t in root.iter(f"{SVG}text") if t.get("class") == "caption"]
    assert len(captions) == scene.num_steps + 1
    groups = [r for r in root.iter(f"{SVG}rect") if r.get("class") == "group"]
    assert [(g.get("data-event"), g.get("data-agents")) for g in groups] == [("0", "0 1"), ("1", "1")]
    assert all(g.find(f"{SVG}animate[@attributeName='visibility']") is not None for g in groups)


def test_a_loop_close_up_shows_only_its_region():
    doc = tiny_doc()
    doc["grid"] = ["." * 30] * 20
    scene = scene_from_dict(doc)
    view = window_view(scene, scene.windows[0], margin=1, lead_in=0)
    assert view.rows[0] == 0 and view.cols[0] == 0 and view.cols[1] < 30
    root = ET.fromstring(svg_animation(scene, view))
    assert len(agents_of(root)) == 3  # agents outside the region are clipped, not dropped


def test_trace_reader_is_tolerant(tmp_path: Path):
    doc = tiny_doc()
    trace = read_trace(write_trace(tmp_path / "trace.jsonl", doc, junk=True))
    assert trace.skipped == ((2, "not JSON: Expecting property name enclosed in double quotes"),)
    first = trace.calls[0]
    assert (first.step, first.loop, first.groups) == (1, None, ((0, 1),))
    assert first.prompt_lines[0] == "[system]"
    about0 = [first.prompt_lines[i] for i in first.about[0]]
    assert about0 == ["Agent 0, Goal: [0, 4], (Position: [0, 1], Not arrived), (Position: [0, 2], Not arrived), "
                      "(Position: [0, 3], Not arrived), (Position: [0, 4], Arrived)"]
    assert 2 not in first.about and len(first.mentions[2]) == 1  # agent 2 only appears in the example
    assert first.reply == json.dumps(doc["events"][0]["groups"])


def test_trace_key_variants():
    call = trace_call({"env_step": "7", "detection_loop": 3, "prompt": "Agent 4: stuck",
                       "response": {"choices": [{"message": {"content": "[]"}}]},
                       "groups": [{"agent_id": [4, 5], "solution": "leader"}]})
    assert (call.step, call.loop, call.reply, call.groups, call.about) == (7, 3, "[]", ((4, 5),), {4: (0,)})
    call = trace_call({"window": {"start": 2}, "request": {"messages": [{"role": "user", "content": [{"text": "hi"}]}]}})
    assert (call.step, call.prompt_lines, call.reply, call.groups) == (2, ("[user]", "hi"), "", ())
    assert parse_groups([{"agent_id": [1, 2], "solution": "leader"}]) == ((1, 2),)
    assert parse_groups("nonsense") == ()
    assert parse_groups([{"agent_id": [1, 2], "solution": "wait"}]) == ()  # not the detector's answer


@pytest.mark.parametrize(
    ("line", "subject", "ids"),
    [
        ("Agent 3, Goal: [4, 5], (Position: [1, 2], Not arrived)", 3, {3}),
        ('{"agent_id": 12, "goal": [1, 2]}', 12, {12}),
        ("Agent 4: goal [1, 2]; near: 5 (arrived), 17 (not arrived).", 4, {4, 5, 17}),
        ('- Agents 3 and 7 not moving: [{"agent_id": [3, 7]}]', None, {3, 7}),
        ("agent_9 wandering", 9, {9}),
        ("no agent here, 5 cells", None, set()),
    ],
)
def test_prompt_line_mentions(line, subject, ids):
    assert line_subject(line) == subject
    assert mentioned_agents(line) == ids


def test_trace_calls_match_detections_by_loop_or_step():
    scene = scene_from_dict(tiny_doc())
    assert match_call(scene, trace_call({"step": 3})) == 1
    assert match_call(scene, trace_call({"step": 3, "loop": 1})) == 0
    assert match_call(scene, trace_call({"step": 2})) is None


def test_viewer_page_is_self_contained(tmp_path: Path):
    doc = tiny_doc()
    doc["instance"] = "tiny</script><script>alert(1)</script>"
    trace = read_trace(write_trace(tmp_path / "t.jsonl", doc))
    page = viewer_html(scene_from_dict(doc), doc, trace)
    assert "<script>alert(1)" not in page
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)  # nothing fetched
    assert "http://" not in page and "https://" not in page
    data = json.loads(re.search(r'<script id="llmdr-data" type="application/json">(.*?)</script>', page, re.S).group(1))
    assert data["name"] == doc["instance"]
    assert data["paths"][1] == [v for cell in doc["paths"][1] for v in cell]
    assert [t["window"] for t in data["trace"]] == [0, 1]
    assert data["events"][0]["roles"] == {"0": "lead", "1": "yield"}


def test_viewer_data_without_trace():
    data = viewer_data(scene_from_dict(tiny_doc()))
    assert data["trace"] is None and data["arrival"] == [4, -1, 0] and data["steps"] == 5


def test_render_file_by_suffix(tmp_path: Path):
    src = tmp_path / "run.json"
    src.write_text(json.dumps(tiny_doc()))
    assert render_file(src, tmp_path / "a.svg").frames == 6
    assert render_file(src, tmp_path / "s.svg", RenderOptions(step=2)).frames == 1
    assert render_file(src, tmp_path / "v.htm").kind == "html"
    assert render_file(src, tmp_path / "l.svg", RenderOptions(loop=2, margin=1)).frames == 4  # steps 2..5
    with pytest.raises(ValueError, match="use one of"):
        render_file(src, tmp_path / "a.txt")
    with pytest.raises(ValueError, match="loops with one: 1, 2"):
        render_document(tiny_doc(), tmp_path / "x.svg", RenderOptions(loop=9))
    with pytest.raises(ValueError, match="outside 0..5"):
        render_document(tiny_doc(), tmp_path / "x.svg", RenderOptions(step=6))


def test_render_command(tmp_path: Path):
    src = tmp_path / "run.json"
    src.write_text(json.dumps(tiny_doc()))
    trace = write_trace(tmp_path / "t.jsonl", tiny_doc(), junk=True)
    runner = CliRunner()
    result = runner.invoke(app, ["render", str(src), "--out", str(tmp_path / "v.html"), "--trace", str(trace)])
    assert result.exit_code == 0, result.output
    assert "trace line 2 skipped" in result.output and (tmp_path / "v.html").exists()
    result = runner.invoke(app, ["render", str(src), "-o", str(tmp_path / "a.svg"), "--steps", "1:3", "--stride", "2"])
    assert result.exit_code == 0 and re.search(r"\(2\s+frames", result.output)  # steps 1 and 3
    bad = runner.invoke(app, ["render", str(src), "-o", str(tmp_path / "a.svg"), "--steps", "3"])
    assert bad.exit_code == 2 and "FIRST:LAST" in bad.output


def test_run_render_option(tmp_path: Path):
    map_file = tmp_path / "pocket.map"
    map_file.write_text("type octile\nheight 2\nwidth 7\nmap\n.......\n@@@.@@@\n")
    out = tmp_path / "run.svg"
    result = CliRunner().invoke(app, ["run", "--map", str(map_file), "--agents", "2", "--method", "llmdr",
                                      "--render", str(out)])
    assert result.exit_code == 0, result.output
    assert len(agents_of(ET.parse(out).getroot())) == 2


def test_import_does_not_load_pillow():
    code = "import sys, llmdr, llmdr.cli, llmdr.render; print('PIL' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_trace_records_helper_matches_the_detector_keys():
    assert set(trace_records(tiny_doc())[0]) >= {"step", "messages", "reply", "groups"}


def test_agent_numbers_only_where_their_digits_are_legible():
    scene = scene_from_dict(tiny_doc())
    big = ET.fromstring(svg_step(scene, full_view(scene, cell=40), 2))
    assert [t.text for a in agents_of(big) for t in a.iter(f"{SVG}text")] == ["0", "1", "2"]
    small = ET.fromstring(svg_step(scene, full_view(scene, cell=8), 2))  # 4 px digits: left out
    assert [t for a in agents_of(small) for t in a.iter(f"{SVG}text")] == []
    assert label_px(12, 7) is None and label_px(9, 7) is None  # 6 px digits; a cell under 10 px
    assert label_px(14, 7) == 7.0 and label_px(14, 1023) is None and label_px(20, 1023) == 8.5


def test_agent_and_around_close_ups(tmp_path: Path):
    doc = tiny_doc()
    doc["grid"] = ["." * 30] * 20
    scene = scene_from_dict(doc)
    view = make_view(scene, RenderOptions(agent=1, margin=1))
    assert (view.rows, view.cols) == ((0, 4), (1, 6)) and view.steps == (0, 1, 2, 3, 4, 5)  # cells (0..1, 2..3) + 1, shifted in
    still = make_view(scene, RenderOptions(agent=1, margin=1), still=2)  # (1, 3) at step 2
    assert (still.rows, still.cols) == ((0, 3), (2, 6))
    around = make_view(scene, RenderOptions(around=(10, 20), margin=2, loop=1))
    assert (around.rows, around.cols) == ((8, 13), (17, 24)) and around.steps == (0, 1, 2, 3, 4, 5)
    with pytest.raises(ValueError, match="no agent 7: the run has agents 0..2"):
        make_view(scene, RenderOptions(agent=7))
    with pytest.raises(ValueError, match=r"cell \(20, 0\) is outside the 20x30 map"):
        make_view(scene, RenderOptions(around=(20, 0)))
    with pytest.raises(ValueError, match="use one of agent and around"):
        RenderOptions(agent=1, around=(0, 0))
    src = tmp_path / "run.json"
    src.write_text(json.dumps(doc))
    runner = CliRunner()
    ok = runner.invoke(app, ["render", str(src), "-o", str(tmp_path / "a.svg"), "--around", "10,20", "--margin", "2"])
    assert ok.exit_code == 0, ok.output
    assert ET.parse(tmp_path / "a.svg").getroot().get("width") == "420"  # 7 columns of 40 px, widened to the legend
    bad = runner.invoke(app, ["render", str(src), "-o", str(tmp_path / "b.svg"), "--around", "10"])
    assert bad.exit_code == 2 and "ROW,COL" in bad.output
    bad = runner.invoke(app, ["render", str(src), "-o", str(tmp_path / "b.svg"), "--agent", "9"])
    assert bad.exit_code == 2 and "no agent 9" in bad.output
