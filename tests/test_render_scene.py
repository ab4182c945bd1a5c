"""The render scene model and frames, and the hand-made trajectory and trace that every
render test uses (imported by the other ``test_render_*`` modules)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from llmdr.render import TrajectoryFormatError, frame_at, full_view, scene_from_dict, window_view
from llmdr.render.frames import auto_cell, step_range

# 3 x 5 map, one obstacle at (1, 2). Agents 0 and 1 meet in row 0 and are resolved in
# steps 1..3 (0 leads, 1 yields into row 1); agent 2 sits on its goal from step 0.
GRID = [".....", "..@..", "....."]
PATHS = [
    [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [0, 4]],  # agent 0: goal (0, 4), arrives at step 4
    [[0, 3], [0, 3], [1, 3], [1, 3], [0, 3], [0, 2]],  # agent 1: goal (0, 1), never arrives
    [[2, 0], [2, 0], [2, 0], [2, 0], [2, 0], [2, 0]],  # agent 2: goal (2, 0), always there
]
GOALS = [[0, 4], [0, 1], [2, 0]]
EVENTS = [
    {"step": 1, "loop": 1, "candidates": [0, 1], "groups": [{"agent_id": [0, 1], "solution": "leader"}],
     "roles": {"0": "lead", "1": "yield"}, "decided_by": "llm", "resolved_steps": 2, "info": {}},
    {"step": 3, "loop": 2, "candidates": [1], "groups": [{"agent_id": [1], "solution": "radiation"}],
     "roles": {"1": "radiate"}, "decided_by": "rules", "resolved_steps": 1, "info": {}},
]


def tiny_doc() -> dict[str, Any]:
    """A trajectory document in the ``llmdr-trajectory/1`` format."""
    return {
        "format": "llmdr-trajectory/1", "instance": "tiny", "grid": list(GRID),
        "starts": [p[0] for p in PATHS], "goals": [list(g) for g in GOALS], "paths": [list(p) for p in PATHS],
        "success": False, "steps": 5, "max_steps": 5,
        "config": {"method": "llmdr", "policy": "greedy", "detector": "llm"},
        "result": {"instance": "tiny", "num_agents": 3, "success": False, "steps": 5},
        "events": [dict(e) for e in EVENTS],
    }


def agent_line(doc: dict[str, Any], agent: int, step: int, steps: int = 4) -> str:
    """One window row in the paper prompt's style."""
    cells = doc["paths"][agent][step : step + steps]
    status = ", ".join(
        f"(Position: {c}, {'Arrived' if c == doc['goals'][agent] else 'Not arrived'})" for c in cells
    )
    return f"Agent {agent}, Goal: {doc['goals'][agent]}, {status}"


def trace_records(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """One trace record per event, as the LLM detector writes them (``messages``, ``reply``)."""
    records = []
    for e in doc["events"]:
        rows = "\n".join(agent_line(doc, a, e["step"]) for a in e["candidates"])
        user = (
            "Examples:\n- Agents 0 and 2 not moving: [{\"agent_id\": [0, 2], \"solution\": \"leader\"}]\n"
            f"Below are the action logs of agents.\n{rows}"
        )
        records.append({
            "format": "llmdr-llm-trace/1", "step": e["step"],
            "messages": [{"role": "system", "content": "You are the manager."}, {"role": "user", "content": user}],
            "reply": json.dumps(e["groups"]), "groups": e["groups"], "decided_by": e["decided_by"],
        })
    return records


def write_trace(path: Path, doc: dict[str, Any], junk: bool = False) -> Path:
    """Write the trace of ``doc`` as JSONL, with an unreadable line when ``junk``."""
    lines = [json.dumps(r) for r in trace_records(doc)]
    if junk:
        lines.insert(1, "{not json")
    path.write_text("\n".join(lines) + "\n")
    return path


# ---- the scene model and frames ------------------------------------------------------------



def test_scene_reads_the_trajectory():
    scene = scene_from_dict(tiny_doc())
    assert (scene.num_agents, scene.num_steps, scene.height, scene.width) == (3, 5, 3, 5)
    assert scene.blocked[1, 2] and scene.blocked.sum() == 1
    assert scene.arrival_steps.tolist() == [4, -1, 0]
    assert [(w.start, w.end, w.loop, w.decided_by) for w in scene.windows] == [(1, 3, 1, "llm"), (3, 4, 2, "rules")]


def roles_at(scene, step):
    window = scene.window_at(step)
    return dict(window.roles) if window is not None else {}


def test_the_later_window_owns_a_shared_step():
    scene = scene_from_dict(tiny_doc())
    assert scene.window_index.tolist() == [-1, 0, 0, 1, 1, -1]
    assert roles_at(scene, 2) == {0: "lead", 1: "yield"}
    assert roles_at(scene, 3) == {1: "radiate"}
    assert roles_at(scene, 5) == {}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"paths": [[[0, 0], [0, 1]], [[0, 3]]]}, "paths"),
        ({"format": "other/1"}, "format"),
        ({"grid": []}, "grid"),
        ({"goals": [[0, 4]]}, "goals"),
        ({"events": [{"loop": 1}]}, r"events\[0\]\.step"),
    ],
)
def test_bad_documents_name_the_field(change, message):
    doc = {**tiny_doc(), **change}
    with pytest.raises(TrajectoryFormatError, match=message):
        scene_from_dict(doc)


def test_a_frame_inside_a_window_has_roles_boxes_and_trails():
    scene = scene_from_dict(tiny_doc())
    frame = frame_at(scene, 2, trail=3)
    assert frame.roles == ("lead", "yield", None)
    assert frame.boxes == ((0, 2, 1, 3),)
    assert frame.trails.shape == (3, 4, 2)
    assert frame.trails[0].tolist() == [[0, 0], [0, 0], [0, 1], [0, 2]]  # padded at the start
    assert frame.arrived.tolist() == [False, False, True]
    assert frame.caption == "step 2/5 · loop 1 · llm · 1 group"
    assert frame_at(scene, 0).caption == "step 0/5 · no resolution active"


def test_views():
    scene = scene_from_dict(tiny_doc())
    assert step_range(scene, 0, 5, 2) == (0, 2, 4, 5)
    view = full_view(scene)
    assert (view.rows, view.cols, view.steps[-1]) == ((0, 3), (0, 5), 5)
    assert view.cell == auto_cell(5, 3) == 40
    close = window_view(scene, scene.windows[1], margin=0, lead_in=1)
    assert close.steps == (2, 3, 4, 5)
    assert np.all(scene.paths[1, 2:6] >= [close.rows[0], close.cols[0]])
