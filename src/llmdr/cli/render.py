"""``llmdr render``: turn a trajectory file into a picture, an animation or an HTML viewer.

``llmdr run --render FILE`` calls :func:`render_trajectory` too. PNG and GIF need Pillow
(``pip install 'llmdr[render]'``); :mod:`llmdr.render` is imported only when a command renders.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from llmdr import ui
from llmdr.ui import make_console

console = make_console()


def render_trajectory(doc: dict[str, Any], out: Path, options: Any = None, trace: Path | None = None) -> None:
    """Render a trajectory document to ``out`` and say what was written.

    Args:
        doc: the trajectory (``Trajectory.to_dict()``).
        out: the output file; its suffix picks the format.
        options: a :class:`llmdr.render.RenderOptions` (default options when ``None``).
        trace: the run's LLM trace, shown by the ``.html`` viewer when the file exists.

    Raises:
        typer.Exit: with code 2 on bad options, a bad document or a missing Pillow.
    """
    from llmdr.errors import LlmdrError
    from llmdr.render import RenderOptions, render_document

    if options is None:
        options = RenderOptions(trace=trace if trace is not None and trace.is_file() else None)

    try:
        report = render_document(doc, out, options)
    except ImportError as exc:
        ui.error(console, f"PNG and GIF need Pillow: pip install 'llmdr[render]' ({exc})")
        raise typer.Exit(2) from None
    except (LlmdrError, ValueError, OSError) as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    for line, reason in report.skipped_trace_lines:
        ui.warning(console, f"trace line {line} skipped: {reason}")
    unit = "step" if report.kind == "html" else "frame"
    frames = f"{report.frames} {unit}{'s' if report.frames != 1 else ''}"
    console.print(f"{report.kind} written to {report.path} ({frames}, {report.seconds:.2f} s)")


def render(
    trajectory: Annotated[Path, typer.Argument(help="trajectory JSON written by llmdr run --out")],
    out: Annotated[Path, typer.Option("--out", "-o", help="output file: .svg, .gif, .png or .html")],
    step: Annotated[int | None, typer.Option(help="a still of this step (.svg, .png; default for .png: the last step)")] = None,
    steps: Annotated[str | None, typer.Option(help="animate only steps FIRST:LAST")] = None,
    stride: Annotated[int, typer.Option(help="animate every N-th step (the last step is always shown)")] = 1,
    fps: Annotated[float, typer.Option(help="animation speed, steps per second")] = 10.0,
    cell: Annotated[int | None, typer.Option(help="pixels per map cell (default: fit about 1280 px)")] = None,
    trail: Annotated[int, typer.Option(help="past moves shown as trails")] = 4,
    loop: Annotated[int | None, typer.Option(help="close-up of the resolution window of this detection loop")] = None,
    agent: Annotated[int | None, typer.Option(help="close-up of this agent: the cells it visits in the steps drawn")] = None,
    around: Annotated[str | None, typer.Option(help="close-up of the cells within --margin of ROW,COL")] = None,
    margin: Annotated[int, typer.Option(help="cells (and, with --loop, steps) around a close-up")] = 4,
    trace: Annotated[Path | None, typer.Option(help="LLM trace (JSONL) to show in the .html viewer")] = None,
) -> None:
    """Render a run: a still (--step), an animation (.svg, .gif) or the interactive viewer (.html)."""
    from llmdr.render import RenderOptions, load_document, parse_cell, parse_steps

    try:
        doc = load_document(trajectory)
        options = RenderOptions(
            step=step, steps=parse_steps(steps) if steps else None, stride=stride, fps=fps, cell=cell,
            trail=trail, loop=loop, agent=agent, around=parse_cell(around) if around else None, margin=margin, trace=trace,
        )
    except (ValueError, OSError) as exc:
        ui.error(console, f"{exc}")
        raise typer.Exit(2) from None
    render_trajectory(doc, out, options)
