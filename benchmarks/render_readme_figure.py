"""Make the README's pictures of a resolved deadlock from the default ``llmdr run``, and their caption.

Runs the default ``llmdr run`` (its own defaults: instance, policy, seed, detector) twice
through the command line, once with ``--method base`` and once with ``--method llmdr``,
takes LLMDR's first detection (both runs are identical up to it; checked) and makes:

- ``docs/resolved-deadlock.png``: a close-up of that spot at the end of the resolution
  window, the policy alone (left) beside LLMDR (right);
- ``docs/resolved-deadlock.gif``: LLMDR's resolution window animated, close up;
- the caption, written from the same trajectories and step as the picture (printed here;
  ``python benchmarks/readme.py --write`` puts it into the README).

Usage: ``python benchmarks/render_readme_figure.py [--out docs]`` (needs ``llmdr[render]``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from llmdr.distances import distance_field
from llmdr.grid import Grid
from llmdr.render import View, scene_from_dict, window_view
from llmdr.render.raster import font, save_gif, still_image
from llmdr.render.scene import Scene, Window
from llmdr.render.style import ROLE_COLOURS

TITLE_PX = 26
PNG_NAME = "resolved-deadlock.png"
GIF_NAME = "resolved-deadlock.gif"
CLI_WIDTH = "200"
"""Terminal width for ``llmdr run`` in a subprocess: wide enough that no table wraps."""

COLOUR_NAMES: dict[str, tuple[int, int, int]] = {
    "orange": (255, 165, 0), "blue": (40, 80, 220), "magenta": (210, 30, 120), "green": (20, 150, 90),
    "red": (220, 30, 30), "purple": (130, 50, 170), "yellow": (240, 220, 30), "grey": (128, 128, 128),
}
"""Plain names for the badge colours of :data:`llmdr.render.style.ROLE_COLOURS` (nearest wins)."""


def cli_argv() -> list[str]:
    """The argv prefix that runs the installed ``llmdr`` command with this Python."""
    found = [e for e in entry_points(group="console_scripts") if e.name == "llmdr"]
    target = found[0].value if found else "llmdr.cli:main"
    module, _, func = target.partition(":")
    return [sys.executable, "-c", f"import sys, {module} as m; sys.argv[0] = 'llmdr'; m.{func}()"]


def run_cli(args: list[str]) -> str:
    """Run ``llmdr ARGS`` in a subprocess (wide terminal, no colour) and return its stdout.

    Raises:
        RuntimeError: when the command fails; the message holds its output.
    """
    env = {**os.environ, "COLUMNS": CLI_WIDTH, "NO_COLOR": "1", "TERM": "dumb"}
    proc = subprocess.run(cli_argv() + args, capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"llmdr {' '.join(args)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
    return proc.stdout


def default_run_documents() -> tuple[dict[str, Any], dict[str, Any]]:
    """The trajectories of the default ``llmdr run``: the policy alone, then with LLMDR."""
    with tempfile.TemporaryDirectory() as tmp:
        docs = []
        for method in ("base", "llmdr"):
            out = Path(tmp) / f"{method}.json"
            run_cli(["run", "--method", method, "--out", str(out)])
            docs.append(json.loads(out.read_text()))
    return docs[0], docs[1]


@dataclass(frozen=True)
class Figure:
    """The README's figure: both scenes, the window shown, the close-up and the caption's facts."""

    base: Scene
    fixed: Scene
    window: Window
    view: View
    policy: str
    grid: Grid


def make_figure(base_doc: dict[str, Any], fixed_doc: dict[str, Any], cell: int = 26) -> Figure:
    """The first LLMDR detection of ``fixed_doc``, checked to start where ``base_doc`` stands too.

    Raises:
        RuntimeError: when LLMDR made no detection, or the two runs differ before it.
    """
    base, fixed = scene_from_dict(base_doc), scene_from_dict(fixed_doc)
    if not fixed.windows:
        raise RuntimeError("the LLMDR run made no detection: nothing to show")
    window = fixed.windows[0]
    if base.num_steps < window.start or not np.array_equal(base.paths[:, : window.start + 1],
                                                           fixed.paths[:, : window.start + 1]):
        raise RuntimeError(f"the runs alone and with LLMDR differ before the first detection (step {window.start})")
    view = window_view(fixed, window, margin=3, lead_in=3, cell=cell)
    return Figure(base, fixed, window, view, str(fixed_doc["result"]["extra"]["policy"]["spec"]), Grid.from_rows(fixed_doc["grid"]))


def titled(image: Image.Image, title: str) -> Image.Image:
    """``image`` under a one-line title."""
    out = Image.new("RGB", (image.width, image.height + TITLE_PX), (255, 255, 255))
    ImageDraw.Draw(out).text((6, 5), title, fill=(20, 20, 24), font=font(15))
    out.paste(image, (0, TITLE_PX))
    return out


def side_by_side(left: Image.Image, right: Image.Image, gap: int = 12) -> Image.Image:
    """``left`` and ``right`` next to each other on white."""
    out = Image.new("RGB", (left.width + gap + right.width, max(left.height, right.height)), (255, 255, 255))
    out.paste(left, (0, 0))
    out.paste(right, (left.width + gap, 0))
    return out


def still(fig: Figure) -> Image.Image:
    """The PNG: both runs at the end of the window, side by side.

    The window's last step is also the first of the next detection's window; the right
    picture draws the groups and roles of the window shown, which the caption describes.
    """
    step = fig.window.end
    view = View(fig.view.rows, fig.view.cols, (step,), fig.view.cell)
    shown = replace(fig.fixed, windows=(fig.window,))
    left = titled(still_image(fig.base, view, step), f"{fig.policy} alone, step {step}")
    right = titled(still_image(shown, view, step), f"{fig.policy} + LLMDR, step {step}")
    return side_by_side(left, right)


def write_figure(fig: Figure, out: Path) -> tuple[Path, Path]:
    """Write the PNG and the GIF into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    png = out / PNG_NAME
    still(fig).save(png, optimize=True)
    gif = save_gif(out / GIF_NAME, fig.fixed, fig.view, fps=4, trail=3)
    return png, gif


def colour_name(rgb: tuple[int, int, int]) -> str:
    """The nearest of :data:`COLOUR_NAMES` to ``rgb``."""
    return min(COLOUR_NAMES, key=lambda n: sum((a - b) ** 2 for a, b in zip(COLOUR_NAMES[n], rgb)))


def words(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def goal_distances(fig: Figure, scene: Scene, agent: int, steps: tuple[int, int]) -> tuple[int, int]:
    """Shortest-path distance of ``agent`` to its goal at both ``steps`` of ``scene``."""
    field = distance_field(fig.grid, (int(scene.goals[agent][0]), int(scene.goals[agent][1])))
    return tuple(int(field[tuple(scene.positions(s)[agent])]) for s in steps)  # type: ignore[return-value]


def caption(fig: Figure, png: str = f"docs/{PNG_NAME}", gif: str = f"docs/{GIF_NAME}") -> str:
    """The README's image line and caption, every fact read from the figure's trajectories.

    Args:
        fig: the figure.
        png, gif: the image paths as the README links them.

    Returns:
        Markdown: the image, a blank line and the caption paragraph.
    """
    w, p = fig.window, fig.policy
    agents = w.agents()
    groups = [f"{words([str(a) for a in g])} ({s})" for g, s in zip(w.groups, w.solutions)]
    who = "the rule engine" if w.decided_by == "rules" else w.decided_by
    roles = [f"{a} {w.roles.get(a, 'free')}" + (f" ({colour_name(ROLE_COLOURS[r])})" if (r := w.roles.get(a)) in ROLE_COLOURS else "")
             for a in agents]
    steps = (w.start, w.end)
    moves = []
    for a in agents:
        (b0, b1), (f0, f1) = goal_distances(fig, fig.base, a, steps), goal_distances(fig, fig.fixed, a, steps)
        moves.append(f"agent {a} {b0} → {b1} alone, {f0} → {f1} with LLMDR")
    count = "one deadlock group" if len(groups) == 1 else f"{len(groups)} deadlock groups"
    return (
        f"![The default `llmdr run` at step {w.end}: {p} alone (left) and with LLMDR (right)]({png})\n\n"
        f"The default `llmdr run` (policy `{p}`, {fig.fixed.name}), first detection (loop {w.loop}, by {who}) at "
        f"step {w.start}: {count}, {'; '.join(groups)}. Both pictures show step {w.end}, the end of the "
        f"resolution window: left, the {p} policy alone; right, LLMDR, with the group outlined in red and each "
        f"role as a badge: {words(roles)}. Steps to goal from step {w.start} to step {w.end}: {'; '.join(moves)}. "
        f"[The resolution, animated]({gif}). Remake both with `python benchmarks/readme.py --write`."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--cell", type=int, default=26, help="pixels per cell")
    args = parser.parse_args()
    fig = make_figure(*default_run_documents(), cell=args.cell)
    png, gif = write_figure(fig, args.out)
    print(f"loop {fig.window.loop}, steps {fig.window.start}-{fig.window.end}, groups {fig.window.groups}: "
          f"wrote {png} and {gif}\n\n{caption(fig)}")


if __name__ == "__main__":
    main()
