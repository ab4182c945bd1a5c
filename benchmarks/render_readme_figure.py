"""Make the README's pictures of a resolved deadlock from the default ``llmdr run``.

Runs the default demo (warehouse, 48 agents, greedy policy) with the policy alone and with
LLMDR, takes LLMDR's first detection (both runs are identical up to it) and writes:

- ``docs/resolved-deadlock.png``: a close-up of that spot at the end of the resolution
  window, the policy alone (left: still stuck) beside LLMDR (right: resolved);
- ``docs/resolved-deadlock.gif``: LLMDR's resolution window animated, close up.

Usage: ``python benchmarks/render_readme_figure.py [--out docs]`` (needs ``llmdr[render]``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from PIL import Image, ImageDraw

from llmdr import Episode, RunConfig, run_episode
from llmdr.cli import default_instance
from llmdr.render import View, scene_from_dict, window_view
from llmdr.render.raster import font, save_gif, still_image
from llmdr.render.scene import Scene, Window

TITLE_PX = 26


def run_both() -> tuple[Episode, Episode]:
    """The default ``llmdr run``: the policy alone, then with LLMDR."""
    inst = default_instance()
    return run_episode(inst, RunConfig(method="base")), run_episode(inst, RunConfig(method="llmdr"))


def first_window(scene: Scene) -> Window:
    if not scene.windows:
        raise SystemExit("the LLMDR run made no detection: nothing to show")
    return scene.windows[0]


def titled(image: Image.Image, title: str) -> Image.Image:
    """``image`` under a one-line title."""
    out = Image.new("RGB", (image.width, image.height + TITLE_PX), (255, 255, 255))
    ImageDraw.Draw(out).text((6, 5), title, fill=(20, 20, 24), font=font(15))
    out.paste(image, (0, TITLE_PX))
    return out


def side_by_side(left: Image.Image, right: Image.Image, gap: int = 12) -> Image.Image:
    out = Image.new("RGB", (left.width + gap + right.width, max(left.height, right.height)), (255, 255, 255))
    out.paste(left, (0, 0))
    out.paste(right, (left.width + gap, 0))
    return out


def group_text(window: Window) -> str:
    roles = ", ".join(f"{a} {window.roles.get(a, 'free')}" for a in window.agents())
    return f"agents {roles}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--cell", type=int, default=26, help="pixels per cell")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    base, fixed = run_both()
    base_scene = scene_from_dict(base.trajectory.to_dict())
    fixed_scene = scene_from_dict(fixed.trajectory.to_dict())
    window = first_window(fixed_scene)
    view = window_view(fixed_scene, window, margin=3, lead_in=3, cell=args.cell)
    step = window.end
    still = View(view.rows, view.cols, (step,), view.cell)
    left = titled(still_image(base_scene, still, step), f"greedy alone, step {step}: still stuck")
    right = titled(still_image(fixed_scene, still, step), f"greedy + LLMDR, step {step}: resolved ({group_text(window)})")
    png = args.out / "resolved-deadlock.png"
    side_by_side(left, right).save(png, optimize=True)
    gif = save_gif(args.out / "resolved-deadlock.gif", fixed_scene, view, fps=4, trail=3)
    print(f"loop {window.loop}, steps {window.start}-{window.end}, groups {window.groups}: wrote {png} and {gif}")


if __name__ == "__main__":
    main()
