"""PNG stills and GIF animations (Pillow), and the render timings of a large episode."""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from llmdr import RunConfig, random_instance, run_episode, warehouse_map
from llmdr.render import RenderOptions, full_view, render_document, scene_from_dict
from llmdr.render.frames import layout
from llmdr.render.style import OBSTACLE, ROLE_COLOURS, agent_colour
from test_render_scene import tiny_doc

Image = pytest.importorskip("PIL.Image", reason="PNG and GIF need Pillow: pip install 'llmdr[render]'")


def test_png_still_draws_map_agents_and_badges(tmp_path: Path):
    doc = tiny_doc()
    scene = scene_from_dict(doc)
    report = render_document(doc, tmp_path / "s.png", RenderOptions(step=2, cell=40))
    im = Image.open(report.path).convert("RGB")
    lay = layout(full_view(scene, cell=40))
    assert im.size == (lay.width_px, lay.height_px)

    def pixel(row: float, col: float) -> tuple[int, int, int]:
        x, y = lay.centre_xy(row, col)
        return im.getpixel((int(x), int(y)))

    assert pixel(1, 2) == OBSTACLE
    x, y = lay.cell_xy(0, 2)
    assert im.getpixel((int(x + 10), int(y + 20))) == agent_colour(0)  # agent 0's disc at (0, 2), left of its label
    x, y = lay.cell_xy(1, 3)
    assert im.getpixel((int(x + 20), int(y + 1))) == ROLE_COLOURS["yield"]  # agent 1's ring at (1, 3)


def test_gif_has_one_frame_per_step_or_stride(tmp_path: Path):
    doc = tiny_doc()
    gif = render_document(doc, tmp_path / "a.gif", RenderOptions(fps=5))
    with Image.open(gif.path) as im:
        assert im.n_frames == 6 == gif.frames
        assert im.info["loop"] == 0
        assert im.info["duration"] == 200
    strided = render_document(doc, tmp_path / "b.gif", RenderOptions(stride=2))
    with Image.open(strided.path) as im:
        assert im.n_frames == 4 == strided.frames  # steps 0, 2, 4 and the last step 5
    one = render_document(doc, tmp_path / "c.gif", RenderOptions(step=3))
    with Image.open(one.path) as im:
        assert im.n_frames == 1


@pytest.fixture(scope="module")
def large_doc() -> dict:
    """The issue's large case: 161x63 warehouse, 64 agents, 512 steps (greedy + LLMDR).

    LLMDR solves it sooner; the paths are held at the goals up to step 512 so that the
    renderers get the full size."""
    inst = random_instance(warehouse_map("warehouse-10-20-10-2-1"), 64, seed=3, max_steps=512)
    doc = run_episode(inst, RunConfig(method="llmdr", max_steps=512)).trajectory.to_dict()
    doc["paths"] = [p + [p[-1]] * (513 - len(p)) for p in doc["paths"]]
    doc["steps"] = 512
    assert doc["events"], "the large case should have detections to draw"
    return doc


@pytest.mark.slow
def test_large_episode_renders_in_seconds(tmp_path: Path, large_doc: dict):
    assert len(large_doc["paths"]) == 64 and len(large_doc["grid"][0]) == 161
    seconds = {}
    for name in ("a.svg", "a.gif", "v.html", "s.png"):
        t0 = time.perf_counter()
        report = render_document(large_doc, tmp_path / name)
        seconds[name] = time.perf_counter() - t0
        assert report.path.stat().st_size > 0
    print("render seconds:", {k: round(v, 2) for k, v in seconds.items()}, "steps:", large_doc["steps"])
    assert max(seconds.values()) < 20, seconds  # a few seconds here; generous for a shared CI machine
    root = ET.parse(tmp_path / "a.svg").getroot()
    assert len([g for g in root.iter("{http://www.w3.org/2000/svg}g") if g.get("class") == "agent"]) == 64
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == large_doc["steps"] + 1
