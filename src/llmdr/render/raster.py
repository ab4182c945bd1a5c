"""PNG stills and GIF animations, drawn with Pillow.

Imported only when a raster picture is asked for, so ``import llmdr`` never loads Pillow.
GIF frames are drawn straight into a fixed 256-colour palette (no per-frame colour
quantisation), on a copy of a background drawn once (map, goals, legend): that keeps a
512-step, 64-agent warehouse episode to a few seconds.

A GIF has one frame per step of the view (``View.steps``, every ``stride``-th step).
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from llmdr.render.frames import (
    FONT_PX,
    LABEL_MIN_CELL_PX,
    LINE_PX,
    Frame,
    View,
    frame_at,
    label_px,
    layout,
    legend_item_px,
)
from llmdr.render.scene import Scene
from llmdr.render.style import (
    FREE_CELL,
    GROUP_OUTLINE,
    HEADER_BG,
    LEGEND,
    MUTED_TEXT,
    OBSTACLE,
    RGB,
    ROLE_COLOURS,
    ROLE_LETTERS,
    TEXT,
    agent_colour,
    text_colour_on,
)

Font = ImageFont.FreeTypeFont | ImageFont.ImageFont
Ink = int | RGB

FIXED_COLOURS: tuple[RGB, ...] = (
    FREE_CELL, OBSTACLE, HEADER_BG, TEXT, MUTED_TEXT, GROUP_OUTLINE, (255, 255, 255), (0, 0, 0), (221, 221, 221),
    *ROLE_COLOURS.values(),
)
AGENT_SLOTS = 256 - 16
"""Palette entries for agent colours; agents beyond that share colours (id mod slots)."""


class _Palette:
    """Ink for a colour: a palette index when drawing GIF frames, the RGB itself for stills."""

    def __init__(self, indexed: bool, num_agents: int) -> None:
        self.indexed = indexed
        self.colours = list(FIXED_COLOURS) + [(0, 0, 0)] * (16 - len(FIXED_COLOURS))
        self.colours += [agent_colour(a) for a in range(min(num_agents, AGENT_SLOTS))]
        self.index = {c: i for i, c in reversed(list(enumerate(self.colours)))}

    def ink(self, rgb: RGB) -> Ink:
        return self.index[rgb] if self.indexed else rgb

    def agent(self, agent: int) -> Ink:
        return self.ink(agent_colour(agent % AGENT_SLOTS))

    def flat(self) -> list[int]:
        return [v for c in self.colours for v in c] + [0] * (3 * (256 - len(self.colours)))


@lru_cache(maxsize=16)
def font(px: int) -> Font:
    """Pillow's bundled font at ``px`` pixels (a bitmap font where FreeType is missing)."""
    try:
        return ImageFont.load_default(size=px)
    except (TypeError, OSError, ImportError):
        return ImageFont.load_default()


class _Painter:
    """Draws frames of one view; the background is drawn once and copied per frame."""

    def __init__(self, scene: Scene, view: View, indexed: bool) -> None:
        self.scene, self.lay = scene, layout(view)
        self.palette = _Palette(indexed, scene.num_agents)
        self.badge_font = font(max(6, int(view.cell * 0.36)))
        self.background = self._background()

    def new_image(self) -> Image.Image:
        mode = "P" if self.palette.indexed else "RGB"
        size = (self.lay.width_px, self.lay.height_px)
        im = Image.new(mode, size, self.palette.ink(HEADER_BG))
        if self.palette.indexed:
            im.putpalette(self.palette.flat())
        return im

    def _background(self) -> Image.Image:
        im = self.new_image()
        d = ImageDraw.Draw(im)
        lay, ink = self.lay, self.palette.ink
        d.rectangle([0, lay.header_px, lay.map_width_px - 1, lay.height_px - 1], fill=ink(FREE_CELL))
        self._obstacles(d)
        self._legend(d)
        c = lay.view.cell
        sw = max(1, c // 8)
        for agent, (r, col) in enumerate(self.scene.goals):
            x, y = lay.cell_xy(r, col)
            if self._inside(x, y):
                d.rectangle([x, y, x + c - 1, y + c - 1], outline=self.palette.agent(agent), width=sw)
        return im

    def _inside(self, x: float, y: float) -> bool:
        return 0 <= x < self.lay.map_width_px and self.lay.header_px <= y < self.lay.height_px

    def _obstacles(self, d: ImageDraw.ImageDraw) -> None:
        v, c = self.lay.view, self.lay.view.cell
        for row in range(v.rows[0], v.rows[1]):
            for col in range(v.cols[0], v.cols[1]):
                if self.scene.blocked[row, col]:
                    x, y = self.lay.cell_xy(row, col)
                    d.rectangle([x, y, x + c - 1, y + c - 1], fill=self.palette.ink(OBSTACLE))

    def _legend(self, d: ImageDraw.ImageDraw) -> None:
        f, ink = font(FONT_PX), self.palette.ink
        for line, items in enumerate(self.lay.legend_rows):
            y = LINE_PX * (line + 1) + 4
            x = 4
            for i in items:
                kind, label, rgb = LEGEND[i]
                box = [x + 2, y + 3, x + 12, y + 13]
                if kind == "badge":
                    d.ellipse(box, fill=ink((221, 221, 221)), outline=ink(rgb), width=2)
                elif kind == "outline":
                    d.rectangle(box, outline=ink(rgb), width=2)
                else:
                    d.rectangle(box, fill=ink(rgb))
                d.text((x + 18, y + 1), label, fill=ink(MUTED_TEXT), font=f)
                x += legend_item_px(label)

    def draw(self, frame: Frame) -> Image.Image:
        """The picture of one frame."""
        im = self.background.copy()
        d = ImageDraw.Draw(im)
        self._trails(d, frame)
        for agent in range(self.scene.num_agents):
            self._agent(d, frame, agent)
        for box in frame.boxes:
            self._box(d, box)
        self._restore_margins(im)
        d.text((4, 4), frame.caption, fill=self.palette.ink(TEXT), font=font(FONT_PX))
        return im

    def _restore_margins(self, im: Image.Image) -> None:
        """Undo what was drawn past the map's edges (agents partly outside a close-up)."""
        lay = self.lay
        if lay.view.rows[0] > 0:
            im.paste(self.background.crop((0, 0, lay.width_px, lay.header_px)), (0, 0))
        if lay.map_width_px < lay.width_px:
            box = (lay.map_width_px, 0, lay.width_px, lay.height_px)
            im.paste(self.background.crop(box), box[:2])

    def _trails(self, d: ImageDraw.ImageDraw, frame: Frame) -> None:
        width = max(1, self.lay.view.cell // 5)
        for agent, trail in enumerate(frame.trails):
            if (trail == trail[-1]).all():
                continue
            pts = [self.lay.centre_xy(int(r), int(c)) for r, c in trail]
            d.line(pts, fill=self.palette.agent(agent), width=width)

    def _agent(self, d: ImageDraw.ImageDraw, frame: Frame, agent: int) -> None:
        c = self.lay.view.cell
        r, col = frame.positions[agent]
        x, y = self.lay.cell_xy(int(r), int(col))
        if not (-c <= x < self.lay.map_width_px and self.lay.header_px - c <= y < self.lay.height_px):
            return
        m = max(1, round(c * 0.08))
        body = [x + m, y + m, x + c - 1 - m, y + c - 1 - m]
        fill = self.palette.agent(agent)
        if frame.arrived[agent]:
            d.rectangle(body, fill=fill)
        else:
            d.ellipse(body, fill=fill)
        px = label_px(c, agent)
        if px is not None:
            ink = self.palette.ink(text_colour_on(agent_colour(agent % AGENT_SLOTS)))
            d.text((x + c / 2, y + c / 2), str(agent), fill=ink, font=font(round(px * 1.1)), anchor="mm")
        role = frame.roles[agent]
        if role in ROLE_COLOURS:
            self._badge(d, x, y, role)

    def _badge(self, d: ImageDraw.ImageDraw, x: float, y: float, role: str) -> None:
        """A ring around the agent and, on cells big enough, a lettered dot at its top right."""
        c, ink = self.lay.view.cell, self.palette.ink(ROLE_COLOURS[role])
        d.ellipse([x - 1, y - 1, x + c, y + c], outline=ink, width=max(1, c // 5))
        if c < LABEL_MIN_CELL_PX:
            return
        r = max(3, c * 0.26)
        cx, cy = x + c - r * 0.3, y + r * 0.3
        d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=ink, outline=self.palette.ink((255, 255, 255)))
        if c >= 16:
            d.text((cx, cy), ROLE_LETTERS[role], fill=self.palette.ink((255, 255, 255)), font=self.badge_font, anchor="mm")

    def _box(self, d: ImageDraw.ImageDraw, box: tuple[int, int, int, int]) -> None:
        r0, c0, r1, c1 = box
        c = self.lay.view.cell
        x0, y0 = self.lay.cell_xy(r0 - 0.25, c0 - 0.25)
        x1, y1 = self.lay.cell_xy(r1 + 1.25, c1 + 1.25)
        d.rectangle([x0, y0, x1, y1], outline=self.palette.ink(GROUP_OUTLINE), width=max(1, c // 6))


def still_image(scene: Scene, view: View, step: int, trail: int = 4) -> Image.Image:
    """An RGB picture of ``step``."""
    return _Painter(scene, view, indexed=False).draw(frame_at(scene, step, trail))


def gif_frames(scene: Scene, view: View, trail: int = 3) -> Iterator[Image.Image]:
    """Palette images of ``view.steps``, one per step, drawn lazily."""
    painter = _Painter(scene, view, indexed=True)
    for step in view.steps:
        yield painter.draw(frame_at(scene, step, trail))


def save_png(path: str | Path, scene: Scene, view: View, step: int, trail: int = 4) -> Path:
    """Write the still of ``step`` as a PNG."""
    p = Path(path)
    still_image(scene, view, step, trail).save(p, format="PNG", optimize=False)
    return p


def save_gif(path: str | Path, scene: Scene, view: View, fps: float = 10.0, trail: int = 3, hold: float = 1.5) -> Path:
    """Write the animation of ``view`` as a looping GIF at ``fps`` frames per second.

    The last frame is held ``hold`` seconds longer before the loop restarts.
    """
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    frame_ms = max(20, round(1000 / fps))
    durations = [frame_ms] * len(view.steps)
    durations[-1] += round(hold * 1000)
    frames = gif_frames(scene, view, trail)
    first = next(frames)
    p = Path(path)
    first.save(p, format="GIF", save_all=True, append_images=frames, duration=durations, loop=0, optimize=False)
    return p
