"""SVG pictures: one step as a still, or the whole episode as an animated (SMIL) SVG.

Every agent is one ``<g class="agent" data-agent="ID">`` element (a disc while moving,
a square once on its goal, a role badge ring during resolution windows, and its
number where the cell is big enough for its digits, see :func:`~llmdr.render.frames.label_px`). The animated SVG moves those same elements with ``animateTransform``; only
key frames where something changes are written, so a 512-step episode stays small.
"""

from __future__ import annotations

from collections.abc import Sequence
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from llmdr.render.frames import FONT_PX, LINE_PX, Frame, Layout, View, frame_at, label_px, layout, legend_item_px
from llmdr.render.scene import Scene
from llmdr.render.style import (
    FREE_CELL,
    GROUP_OUTLINE,
    HEADER_BG,
    LEGEND,
    MUTED_TEXT,
    OBSTACLE,
    ROLE_COLOURS,
    TEXT,
    agent_colour,
    hex_colour,
    text_colour_on,
)

HOLD_SECONDS = 1.5
"""The animation rests this long on its last frame before it loops."""


def svg_step(scene: Scene, view: View, step: int, trail: int = 4) -> str:
    """A still SVG of ``step``: map, goals, trails, agents, group outlines, caption, legend."""
    lay = layout(view)
    frame = frame_at(scene, step, trail)
    parts = [*_document_head(scene, lay), _text(4, LINE_PX, frame.caption, "caption")]
    parts.append(f'<g clip-path="url(#map-clip)">{_trails(lay, frame)}{_boxes(lay, frame)}')
    parts.append('<g class="agents">')
    for agent in range(scene.num_agents):
        r, c = frame.positions[agent]
        x, y = lay.centre_xy(r, c)
        role = frame.roles[agent]
        parts.append(_agent(agent, lay.view.cell, x, y, bool(frame.arrived[agent]), role))
    parts.append("</g></g></svg>")
    return "".join(parts)


def svg_animation(scene: Scene, view: View, fps: float = 10.0) -> str:
    """An animated SVG of ``view.steps`` at ``fps`` steps per second, looping."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    lay = layout(view)
    frames = [frame_at(scene, s, 0) for s in view.steps]
    clock = _Clock(len(frames), fps)
    parts = [*_document_head(scene, lay)]
    parts.extend(_animated_captions(frames, clock))
    parts.append('<g clip-path="url(#map-clip)">')
    parts.extend(_animated_boxes(scene, lay, frames, clock))
    parts.append('<g class="agents">')
    for agent in range(scene.num_agents):
        parts.append(_animated_agent(agent, lay, frames, clock))
    parts.append("</g></g></svg>")
    return "".join(parts)


class _Clock:
    """Key times of an animation of ``count`` frames at ``fps``, with a hold at the end."""

    def __init__(self, count: int, fps: float) -> None:
        self.count = count
        self.play = max(count - 1, 1) / fps
        self.dur = self.play + HOLD_SECONDS

    def key_time(self, frame: int) -> float:
        """Fraction of the loop at which ``frame`` is shown."""
        return min(1.0, frame / max(self.count - 1, 1) * self.play / self.dur)

    def attrs(self) -> str:
        return f'dur="{_n(self.dur, 3)}s" repeatCount="indefinite"'


def _n(x: float, digits: int = 1) -> str:
    """A compact decimal."""
    s = f"{x:.{digits}f}".rstrip("0").rstrip(".")
    return s if s not in ("", "-0") else "0"


def _text(x: float, y: float, text: str, cls: str, extra: str = "") -> str:
    return f'<text class="{cls}" x="{_n(x)}" y="{_n(y)}"{extra}>{escape(text)}</text>'


def _document_head(scene: Scene, lay: Layout) -> list[str]:
    """The opening tag, styles, header, legend, map and goals."""
    w, h, hp = lay.width_px, lay.height_px, lay.header_px
    mw, mh = lay.map_width_px, lay.map_height_px
    return [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" '
        f'font-family="DejaVu Sans, Arial, sans-serif" font-size="{FONT_PX}" data-agents="{scene.num_agents}">',
        f"<title>{escape(scene.name)}</title>",
        "<style>.agent text{text-anchor:middle;dominant-baseline:central;font-weight:bold}"
        f".caption{{fill:{hex_colour(TEXT)}}}.legend text{{fill:{hex_colour(MUTED_TEXT)}}}</style>",
        f'<defs><clipPath id="map-clip"><rect x="0" y="{hp}" width="{mw}" height="{mh}"/></clipPath></defs>',
        f'<rect width="{w}" height="{h}" fill="{hex_colour(HEADER_BG)}"/>',
        _legend(lay),
        f'<rect class="free" x="0" y="{hp}" width="{mw}" height="{mh}" fill="{hex_colour(FREE_CELL)}"/>',
        f'<path class="obstacles" fill="{hex_colour(OBSTACLE)}" d="{_obstacle_path(scene, lay)}"/>',
        _goals(scene, lay),
    ]


def _legend(lay: Layout) -> str:
    parts = ['<g class="legend">']
    for line, items in enumerate(lay.legend_rows):
        y = LINE_PX * (line + 2)
        x = 4.0
        for i in items:
            kind, label, rgb = LEGEND[i]
            parts.append(_legend_mark(kind, x + 7, y - 4, hex_colour(rgb)))
            parts.append(_text(x + 18, y, label, "legend-label"))
            x += legend_item_px(label)
    parts.append("</g>")
    return "".join(parts)


def _legend_mark(kind: str, x: float, y: float, colour: str) -> str:
    if kind == "badge":
        return f'<circle cx="{_n(x)}" cy="{_n(y)}" r="5" fill="#ddd" stroke="{colour}" stroke-width="2.5"/>'
    if kind == "outline":
        return f'<rect x="{_n(x - 6)}" y="{_n(y - 6)}" width="12" height="12" fill="none" stroke="{colour}" stroke-width="2" stroke-dasharray="3 2"/>'
    return f'<rect x="{_n(x - 5)}" y="{_n(y - 5)}" width="10" height="10" fill="{colour}"/>'


def _obstacle_path(scene: Scene, lay: Layout) -> str:
    """Blocked cells of the view as horizontal runs in one path."""
    v, c = lay.view, lay.view.cell
    out = []
    for row in range(v.rows[0], v.rows[1]):
        line = scene.blocked[row, v.cols[0] : v.cols[1]].astype(np.int8)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], line, [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            x, y = lay.cell_xy(row, v.cols[0] + int(start))
            out.append(f"M{_n(x)} {_n(y)}h{(stop - start) * c}v{c}h-{(stop - start) * c}z")
    return "".join(out)


def _goals(scene: Scene, lay: Layout) -> str:
    c = lay.view.cell
    sw = max(1.0, c / 8)
    parts = ['<g class="goals" clip-path="url(#map-clip)">']
    for agent, (r, col) in enumerate(scene.goals):
        x, y = lay.cell_xy(r, col)
        parts.append(
            f'<rect class="goal" data-agent="{agent}" x="{_n(x + sw / 2)}" y="{_n(y + sw / 2)}" '
            f'width="{_n(c - sw)}" height="{_n(c - sw)}" fill="none" '
            f'stroke="{hex_colour(agent_colour(agent))}" stroke-width="{_n(sw)}"/>'
        )
    parts.append("</g>")
    return "".join(parts)


def _trails(lay: Layout, frame: Frame) -> str:
    parts = ['<g class="trails" fill="none" stroke-linecap="round" stroke-linejoin="round" opacity="0.55">']
    width = _n(max(1.0, lay.view.cell / 5))
    for agent, trail in enumerate(frame.trails):
        if (trail == trail[-1]).all():
            continue
        pts = " ".join(f"{_n(x)},{_n(y)}" for x, y in (lay.centre_xy(r, c) for r, c in trail))
        parts.append(f'<polyline points="{pts}" stroke="{hex_colour(agent_colour(agent))}" stroke-width="{width}"/>')
    parts.append("</g>")
    return "".join(parts)


def _box_rect(lay: Layout, box: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
    """Pixel ``(x, y, width, height)`` of a group's outline, half a cell outside its cells."""
    r0, c0, r1, c1 = box
    c = lay.view.cell
    x, y = lay.cell_xy(r0 - 0.25, c0 - 0.25)
    return (x, y, (c1 - c0 + 1.5) * c, (r1 - r0 + 1.5) * c)


def _box_style(lay: Layout) -> str:
    sw = max(1.5, lay.view.cell / 6)
    return (
        f'fill="none" stroke="{hex_colour(GROUP_OUTLINE)}" stroke-width="{_n(sw)}" '
        f'stroke-dasharray="{_n(sw * 2)} {_n(sw)}" rx="{_n(lay.view.cell / 3)}"'
    )


def _boxes(lay: Layout, frame: Frame) -> str:
    parts = ['<g class="groups">']
    for box in frame.boxes:
        x, y, w, h = _box_rect(lay, box)
        parts.append(f'<rect class="group" x="{_n(x)}" y="{_n(y)}" width="{_n(w)}" height="{_n(h)}" {_box_style(lay)}/>')
    parts.append("</g>")
    return "".join(parts)


def _el(tag: str, attrs: str, child: str = "") -> str:
    """An element, self-closed unless it has a child."""
    return f"<{tag} {attrs}>{child}</{tag}>" if child else f"<{tag} {attrs}/>"


def _agent(
    agent: int, cell: int, x: float, y: float, arrived: bool, role: str | None, anims: dict[str, str] | None = None
) -> str:
    """One agent's element centred at pixel ``(x, y)``.

    ``anims`` maps a child (``body``, ``arrived``, ``badge``, ``motion``) to its SMIL animation.
    """
    anims = anims or {}
    rgb = agent_colour(agent)
    fill, ink = hex_colour(rgb), hex_colour(text_colour_on(rgb))
    half = cell * 0.42
    badge = hex_colour(ROLE_COLOURS[role]) if role in ROLE_COLOURS else "none"
    disc, square = ("none", "inline") if arrived else ("inline", "none")
    px = label_px(cell, agent)
    label = f'<text font-size="{_n(px)}" fill="{ink}">{agent}</text>' if px is not None else ""
    return (
        f'<g class="agent" id="agent-{agent}" data-agent="{agent}" transform="translate({_n(x)} {_n(y)})">'
        + _el("circle", f'class="body" r="{_n(half)}" fill="{fill}" display="{disc}"', anims.get("body", ""))
        + _el(
            "rect",
            f'class="arrived" x="{_n(-half)}" y="{_n(-half)}" width="{_n(2 * half)}" height="{_n(2 * half)}" '
            f'fill="{fill}" display="{square}"',
            anims.get("arrived", ""),
        )
        + _el(
            "circle",
            f'class="badge" r="{_n(cell * 0.5)}" fill="none" stroke="{badge}" stroke-width="{_n(max(1.0, cell * 0.16))}"',
            anims.get("badge", ""),
        )
        + f'{label}{anims.get("motion", "")}</g>'
    )


def _discrete(attr: str, values: Sequence[str], clock: _Clock) -> str:
    """A discrete SMIL animation of ``attr`` over frames; only changes are written."""
    keys: list[str] = []
    vals: list[str] = []
    for i, v in enumerate(values):
        if not vals or v != vals[-1]:
            keys.append(_n(clock.key_time(i), 4))
            vals.append(v)
    if len(vals) == 1:
        return ""
    return (
        f'<animate attributeName="{attr}" values="{";".join(vals)}" keyTimes="{";".join(keys)}" '
        f'calcMode="discrete" {clock.attrs()}/>'
    )


def _motion(centres: list[tuple[float, float]], clock: _Clock) -> str:
    """Linear motion through the frames' centres, written at the frames where motion starts or stops."""
    n = len(centres)
    keep = [i for i in range(n) if i in (0, n - 1) or centres[i] != centres[i - 1] or centres[i] != centres[i + 1]]
    if len(keep) <= 2 and centres[0] == centres[-1]:
        return ""
    keys = [_n(clock.key_time(i), 5) for i in keep] + ["1"]
    vals = [f"{_n(centres[i][0])} {_n(centres[i][1])}" for i in keep]
    vals.append(vals[-1])
    return (
        f'<animateTransform attributeName="transform" type="translate" values="{";".join(vals)}" '
        f'keyTimes="{";".join(keys)}" {clock.attrs()}/>'
    )


def _animated_agent(agent: int, lay: Layout, frames: list[Frame], clock: _Clock) -> str:
    centres = [lay.centre_xy(*f.positions[agent]) for f in frames]
    arrived = [bool(f.arrived[agent]) for f in frames]
    # "transparent", not "none": Chromium draws an animated stroke of "none" black
    badges = [hex_colour(ROLE_COLOURS[r]) if (r := f.roles[agent]) in ROLE_COLOURS else "transparent" for f in frames]
    anims = {
        "body": _discrete("display", ["none" if a else "inline" for a in arrived], clock),
        "arrived": _discrete("display", ["inline" if a else "none" for a in arrived], clock),
        "badge": _discrete("stroke", badges, clock),
        "motion": _motion(centres, clock),
    }
    x, y = centres[0]
    return _agent(agent, lay.view.cell, x, y, arrived[0], frames[0].roles[agent], anims)


def _animated_captions(frames: list[Frame], clock: _Clock) -> list[str]:
    """One caption per frame, each visible only during its frame."""
    parts = ['<g class="captions">']
    for i, frame in enumerate(frames):
        if len(frames) == 1:
            parts.append(_text(4, LINE_PX, frame.caption, "caption"))
            continue
        shown = ["hidden"] * len(frames)
        shown[i] = "visible"
        anim = _discrete("visibility", shown, clock)
        parts.append(_text(4, LINE_PX, frame.caption, "caption", f' visibility="{"visible" if i == 0 else "hidden"}"').replace(
            "</text>", f"{anim}</text>"
        ))
    parts.append("</g>")
    return parts


def _animated_boxes(scene: Scene, lay: Layout, frames: list[Frame], clock: _Clock) -> list[str]:
    """Each group of each window as one rectangle, shown and reshaped during its window."""
    parts = ['<g class="groups">']
    for w in scene.windows:
        for g, group in enumerate(w.groups):
            geo = []
            for f in frames:
                open_here = scene.window_at(f.step) is w
                box = f.boxes[g] if open_here and g < len(f.boxes) else None
                geo.append(_box_rect(lay, box) if box else None)
            if not any(geo):
                continue
            parts.append(_animated_box(lay, geo, clock, w.index, group))
    parts.append("</g>")
    return parts


def _animated_box(
    lay: Layout, geo: list[tuple[float, float, float, float] | None], clock: _Clock, event: int, group: tuple[int, ...]
) -> str:
    first = next(g for g in geo if g)
    filled = [g or first for g in geo]
    anims = "".join(
        _discrete(attr, [_n(g[k]) for g in filled], clock) for k, attr in enumerate(("x", "y", "width", "height"))
    )
    anims += _discrete("visibility", ["visible" if g else "hidden" for g in geo], clock)
    x, y, w, h = filled[0]
    vis = "visible" if geo[0] else "hidden"
    members = quoteattr(" ".join(map(str, group)))
    return (
        f'<rect class="group" data-event="{event}" data-agents={members} x="{_n(x)}" y="{_n(y)}" '
        f'width="{_n(w)}" height="{_n(h)}" visibility="{vis}" {_box_style(lay)}>{anims}</rect>'
    )
