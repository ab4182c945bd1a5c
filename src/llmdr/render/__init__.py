"""Pictures of episodes: stills (SVG, PNG), animations (SVG, GIF) and an HTML viewer.

Start with :func:`render_file`; the modules, one concept each:

- :mod:`~llmdr.render.scene`: the trajectory read once, queried per step;
- :mod:`~llmdr.render.frames`: views (region, steps, cell size) and per-step frames;
- :mod:`~llmdr.render.style`: colours and the legend;
- :mod:`~llmdr.render.svg`, :mod:`~llmdr.render.raster` (Pillow), :mod:`~llmdr.render.html`;
- :mod:`~llmdr.render.trace`: the LLM detector's trace, for the viewer.

Importing this package does not import Pillow.
"""

from llmdr.render.files import (
    FORMATS,
    RenderOptions,
    RenderReport,
    make_view,
    parse_cell,
    parse_steps,
    render_document,
    render_file,
)
from llmdr.render.frames import Frame, View, frame_at, full_view, window_view
from llmdr.render.scene import Scene, TrajectoryFormatError, Window, load_document, load_scene, scene_from_dict
from llmdr.render.trace import Trace, TraceCall, mentioned_agents, read_trace

__all__ = [
    "FORMATS", "Frame", "RenderOptions", "RenderReport", "Scene", "Trace", "TraceCall", "TrajectoryFormatError", "View",
    "Window", "frame_at", "full_view", "load_document", "load_scene", "make_view", "mentioned_agents", "parse_cell", "parse_steps", "read_trace",
    "render_document", "render_file", "scene_from_dict", "window_view",
]
