"""Render a trajectory to a file, the format chosen by the file's suffix.

``.svg`` (a still with ``step``, else the animation), ``.gif`` (the animation), ``.png``
(a still, of ``step`` or the last step) and ``.html`` (the interactive viewer). Pillow is
imported only for ``.gif`` and ``.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from llmdr.render.frames import View, agent_view, around_view, full_view, step_range, window_view
from llmdr.render.scene import Scene, TrajectoryFormatError, load_document, scene_from_dict
from llmdr.render.trace import Trace, read_trace

FORMATS = (".svg", ".gif", ".png", ".html")


@dataclass(frozen=True)
class RenderOptions:
    """How to render.

    Attributes:
        step: draw a still of this step (``.svg``, ``.png``; a one-frame ``.gif``).
        steps: ``(first, last)`` steps of an animation; ``None`` = the whole episode.
        stride: animate every ``stride``-th step (the last step is always included).
        fps: animation speed in steps per second.
        cell: pixels per map cell; ``None`` picks one from the view's size.
        trail: how many past moves the trails show.
        loop: close up on the resolution window of this detection loop (map region
            around its groups, steps of its window plus ``margin`` before and after).
        agent: close up on this agent: the cells it visits during the steps drawn, plus ``margin``.
        around: close up on the cells within ``margin`` of this ``(row, col)``.
        margin: cells (and steps) around a close-up.
        trace: the LLM trace (JSONL) to show in the ``.html`` viewer.
    """

    step: int | None = None
    steps: tuple[int, int] | None = None
    stride: int = 1
    fps: float = 10.0
    cell: int | None = None
    trail: int = 4
    loop: int | None = None
    agent: int | None = None
    around: tuple[int, int] | None = None
    margin: int = 4
    trace: Path | None = None

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ValueError(f"stride must be >= 1, got {self.stride}")
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        if self.trail < 0 or self.margin < 0:
            raise ValueError(f"trail and margin must be >= 0, got {self.trail} and {self.margin}")
        if self.agent is not None and self.around is not None:
            raise ValueError("use one of agent and around: both choose the region of a close-up")
        if self.steps is not None and self.steps[1] < self.steps[0]:
            raise ValueError(f"steps must be first:last with first <= last, got {self.steps}")


@dataclass(frozen=True)
class RenderReport:
    """What was written: the file, its format, how many frames, how long it took, and
    the trace lines that could not be read."""

    path: Path
    kind: str
    frames: int
    seconds: float
    skipped_trace_lines: tuple[tuple[int, str], ...] = ()


def parse_steps(text: str) -> tuple[int, int]:
    """``"A:B"`` as ``(A, B)``."""
    try:
        first, last = (int(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"steps must look like FIRST:LAST, got {text!r}") from None
    return (first, last)


def parse_cell(text: str) -> tuple[int, int]:
    """``"ROW,COL"`` as ``(ROW, COL)``."""
    try:
        row, col = (int(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"a cell must look like ROW,COL, got {text!r}") from None
    return (row, col)


def output_kind(path: Path) -> str:
    """The format of ``path`` from its suffix."""
    suffix = path.suffix.lower()
    suffix = ".html" if suffix == ".htm" else suffix
    if suffix not in FORMATS:
        raise ValueError(f"cannot render to {path.name!r}: use one of {', '.join(FORMATS)}")
    return suffix[1:]


def make_view(scene: Scene, options: RenderOptions, still: int | None = None) -> View:
    """The view the options ask for: the steps of a loop's window, of a range or all of them
    (just ``still`` for a still), over a close-up (``agent``, ``around``, ``loop``) or the whole map.

    Raises:
        ValueError: an unknown loop or agent, or a cell outside the map.
    """
    view = full_view(scene, options.cell, options.stride)
    if options.loop is not None:
        window = next((w for w in scene.windows if w.loop == options.loop), None)
        if window is None:
            loops = ", ".join(str(w.loop) for w in scene.windows) or "none"
            raise ValueError(f"no resolution window for loop {options.loop} (loops with one: {loops})")
        view = window_view(scene, window, options.margin, options.margin, options.cell)
        view = View(view.rows, view.cols, step_range(scene, view.steps[0], view.steps[-1], options.stride), view.cell)
    elif options.steps is not None:
        view = View(view.rows, view.cols, step_range(scene, options.steps[0], options.steps[1], options.stride), view.cell)
    steps = (still,) if still is not None else view.steps
    if options.agent is not None:
        return _with_steps(agent_view(scene, options.agent, steps, options.margin, options.cell), view.steps)
    if options.around is not None:
        return _with_steps(around_view(scene, options.around, steps, options.margin, options.cell), view.steps)
    return view


def _with_steps(view: View, steps: tuple[int, ...]) -> View:
    return View(view.rows, view.cols, steps, view.cell)


def render_document(doc: dict[str, Any], out: str | Path, options: RenderOptions | None = None) -> RenderReport:
    """Render a trajectory document (``Trajectory.to_dict()``) to ``out``.

    Raises:
        ValueError: unknown suffix or bad options (``TrajectoryFormatError`` for a bad document).
    """
    options = options or RenderOptions()
    path = Path(out)
    kind = output_kind(path)
    t0 = time.perf_counter()
    scene = scene_from_dict(doc)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames, skipped = _write(kind, path, scene, doc, options)
    return RenderReport(path, kind, frames, time.perf_counter() - t0, skipped)


def render_file(trajectory: str | Path, out: str | Path, options: RenderOptions | None = None) -> RenderReport:
    """Render the trajectory file ``trajectory`` (from ``llmdr run --out``) to ``out``."""
    return render_document(load_document(trajectory), out, options)


def _write(
    kind: str, path: Path, scene: Scene, doc: dict[str, Any], options: RenderOptions
) -> tuple[int, tuple[tuple[int, str], ...]]:
    if kind == "html":
        from llmdr.render.html import save_html

        trace = read_trace(options.trace) if options.trace is not None else None
        save_html(path, scene, doc, trace)
        return scene.num_steps + 1, _skipped(trace)
    still = options.step if options.step is not None else (scene.num_steps if kind == "png" else None)
    if still is not None and not 0 <= still <= scene.num_steps:
        raise TrajectoryFormatError(f"step {still} is outside 0..{scene.num_steps}")
    view = make_view(scene, options, still)
    if kind == "svg":
        from llmdr.render.svg import svg_animation, svg_step

        text = svg_step(scene, view, still, options.trail) if still is not None else svg_animation(scene, view, options.fps)
        path.write_text(text, encoding="utf-8")
        return (1 if still is not None else len(view.steps)), ()
    from llmdr.render import raster

    if kind == "png":
        raster.save_png(path, scene, view, still if still is not None else scene.num_steps, options.trail)
        return 1, ()
    if still is not None:
        view = View(view.rows, view.cols, (still,), view.cell)
    raster.save_gif(path, scene, view, options.fps, min(options.trail, 3))
    return len(view.steps), ()


def _skipped(trace: Trace | None) -> tuple[tuple[int, str], ...]:
    return trace.skipped if trace is not None else ()
