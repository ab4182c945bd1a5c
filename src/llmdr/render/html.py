"""The self-contained HTML viewer: one file with the episode's data, styles and script.

The page needs no network: the template (``templates/viewer.html``) carries its CSS and
JavaScript inline, and the episode is embedded as JSON. The map is drawn on a canvas
through a camera (zoom, pan, "follow"), the obstacles once at one pixel per cell and only
the agents in view each frame, so a frame of 1,024 agents takes a few milliseconds
(``tests/test_render_browser.py`` holds it to a median of 8 ms). Beside the map: the list
of detections (a click zooms to the group and plays its resolution), a minimap when
zoomed, (row, col) axes and a timeline with a step axis and a legend.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

from llmdr.render.scene import Scene, Window
from llmdr.render.style import (
    DECIDER_COLOURS,
    FREE_CELL,
    GROUP_OUTLINE,
    OBSTACLE,
    OTHER_DECIDER,
    ROLE_COLOURS,
    agent_colour,
    hex_colour,
    text_colour_on,
)
from llmdr.render.trace import Trace, TraceCall

TEMPLATE = "viewer.html"
DATA_MARK = "__LLMDR_DATA__"
TITLE_MARK = "__LLMDR_TITLE__"


def viewer_data(scene: Scene, doc: dict[str, Any] | None = None, trace: Trace | None = None) -> dict[str, Any]:
    """Everything the page shows, as plain JSON-ready values.

    Args:
        scene: the episode.
        doc: the trajectory document, for its config and result (optional).
        trace: the LLM trace, when there is one.
    """
    doc = doc or {}
    return {
        "name": scene.name,
        "height": scene.height,
        "width": scene.width,
        "grid": ["".join("@" if b else "." for b in row) for row in scene.blocked],
        "steps": scene.num_steps,
        "paths": [agent.reshape(-1).tolist() for agent in scene.paths],  # per agent [r0, c0, r1, c1, ...]
        "goals": scene.goals.tolist(),
        "arrival": scene.arrival_steps.tolist(),
        "colours": [hex_colour(agent_colour(a)) for a in range(scene.num_agents)],
        "inks": [hex_colour(text_colour_on(agent_colour(a))) for a in range(scene.num_agents)],
        "events": [_event(w) for w in scene.windows],
        "success": scene.success,
        "method": scene.method,
        "config": doc.get("config") or {},
        "result": doc.get("result") or {},
        "trace": _trace(scene, trace) if trace is not None else None,
        "style": {
            "free": hex_colour(FREE_CELL),
            "obstacle": hex_colour(OBSTACLE),
            "group": hex_colour(GROUP_OUTLINE),
            "roles": {r: hex_colour(c) for r, c in ROLE_COLOURS.items()},
            "deciders": {d: hex_colour(c) for d, c in DECIDER_COLOURS.items()},
            "otherDecider": hex_colour(OTHER_DECIDER),
        },
    }


def _event(w: Window) -> dict[str, Any]:
    return {
        "index": w.index,
        "start": w.start,
        "end": w.end,
        "loop": w.loop,
        "groups": [list(g) for g in w.groups],
        "solutions": list(w.solutions),
        "roles": {str(a): r for a, r in w.roles.items()},
        "decidedBy": w.decided_by,
    }


def match_call(scene: Scene, call: TraceCall) -> int | None:
    """The index (into ``scene.windows``) of the detection a trace call belongs to, if any:
    same loop when both record one, else same start step."""
    for i, w in enumerate(scene.windows):
        if call.loop is not None and call.loop == w.loop:
            return i
    if call.loop is None and call.step is not None:
        for i, w in enumerate(scene.windows):
            if call.step == w.start:
                return i
    return None


def _trace(scene: Scene, trace: Trace) -> list[dict[str, Any]]:
    return [
        {
            "line": c.line,
            "step": c.step,
            "loop": c.loop,
            "window": match_call(scene, c),
            "lines": list(c.prompt_lines),
            "reply": c.reply,
            "groups": [list(g) for g in c.groups],
            "about": {str(a): list(v) for a, v in c.about.items()},
            "mentions": {str(a): list(v) for a, v in c.mentions.items()},
        }
        for c in trace.calls
    ]


def viewer_html(scene: Scene, doc: dict[str, Any] | None = None, trace: Trace | None = None) -> str:
    """The viewer page for ``scene`` as one HTML string."""
    template = resources.files("llmdr.render").joinpath("templates", TEMPLATE).read_text(encoding="utf-8")
    data = json.dumps(viewer_data(scene, doc, trace), separators=(",", ":")).replace("<", "\\u003c")
    return template.replace(TITLE_MARK, escape(scene.name)).replace(DATA_MARK, data)


def save_html(path: str | Path, scene: Scene, doc: dict[str, Any] | None = None, trace: Trace | None = None) -> Path:
    """Write the viewer page for ``scene``."""
    p = Path(path)
    p.write_text(viewer_html(scene, doc, trace), encoding="utf-8")
    return p
