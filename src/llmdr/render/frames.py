"""What one picture shows: the view (map region, steps, cell size) and each step's frame.

Both the SVG and the raster renderers draw from these, so a PNG, an SVG and a GIF of
the same step agree. Coordinates are ``(row, col)`` cells; pixels appear only in
:class:`Layout`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llmdr.render.scene import Scene, Window
from llmdr.render.style import LEGEND
from llmdr.types import BoolArray, IntArray

TARGET_WIDTH_PX = 1280
MIN_CELL_PX, MAX_CELL_PX = 4, 40
LINE_PX = 18
FONT_PX = 12
MIN_WIDTH_PX = 420
"""Pictures are at least this wide so the caption and legend fit; a narrower map is drawn at the left."""
LABEL_MIN_CELL_PX = 10
"""Agent numbers are drawn only when a cell is at least this many pixels wide."""
LABEL_MIN_FONT_PX = 7
"""... and only when the number's digits fit the cell at least this many pixels high."""


@dataclass(frozen=True)
class View:
    """The part of an episode a picture shows.

    Attributes:
        rows: ``(first, last + 1)`` map rows shown.
        cols: ``(first, last + 1)`` map columns shown.
        steps: the steps drawn, in order (one frame each).
        cell: pixels per cell.
    """

    rows: tuple[int, int]
    cols: tuple[int, int]
    steps: tuple[int, ...]
    cell: int

    def __post_init__(self) -> None:
        if self.rows[1] <= self.rows[0] or self.cols[1] <= self.cols[0]:
            raise ValueError(f"empty view: rows {self.rows}, cols {self.cols}")
        if not self.steps:
            raise ValueError("a view needs at least one step")
        if not MIN_CELL_PX // 2 <= self.cell <= 4 * MAX_CELL_PX:
            raise ValueError(f"cell must be {MIN_CELL_PX // 2}..{4 * MAX_CELL_PX} pixels, got {self.cell}")

    @property
    def height(self) -> int:
        return self.rows[1] - self.rows[0]

    @property
    def width(self) -> int:
        return self.cols[1] - self.cols[0]


@dataclass(frozen=True)
class Layout:
    """Pixel geometry of a view: a header (caption and legend) above the map."""

    view: View
    legend_rows: tuple[tuple[int, ...], ...]  # indices into LEGEND, per header line after the caption

    @property
    def header_px(self) -> int:
        return LINE_PX * (1 + len(self.legend_rows)) + 8

    @property
    def map_width_px(self) -> int:
        return self.view.width * self.view.cell

    @property
    def map_height_px(self) -> int:
        return self.view.height * self.view.cell

    @property
    def width_px(self) -> int:
        return max(self.map_width_px, MIN_WIDTH_PX)

    @property
    def height_px(self) -> int:
        return self.header_px + self.map_height_px

    def cell_xy(self, row: float, col: float) -> tuple[float, float]:
        """Top-left pixel of cell ``(row, col)`` (map coordinates)."""
        c = self.view.cell
        return ((col - self.view.cols[0]) * c, self.header_px + (row - self.view.rows[0]) * c)

    def centre_xy(self, row: float, col: float) -> tuple[float, float]:
        """Centre pixel of cell ``(row, col)``."""
        x, y = self.cell_xy(row, col)
        half = self.view.cell / 2
        return (x + half, y + half)


@dataclass(frozen=True)
class Frame:
    """Everything drawn at one step.

    Attributes:
        step: the step.
        positions: ``(num_agents, 2)`` cells.
        arrived: ``(num_agents,)`` on its goal.
        roles: per agent, its role in the open window or ``None``.
        boxes: per deadlock group of the open window, its ``(row0, col0, row1, col1)``
            cell bounding box (inclusive) at this step.
        trails: ``(num_agents, trail + 1, 2)`` the last positions, oldest first.
        caption: the header text (step counter, loop, decider).
    """

    step: int
    positions: IntArray
    arrived: BoolArray
    roles: tuple[str | None, ...]
    boxes: tuple[tuple[int, int, int, int], ...]
    trails: IntArray
    caption: str


def auto_cell(width: int, height: int, target_px: int = TARGET_WIDTH_PX) -> int:
    """A cell size that makes a ``width`` x ``height`` view about ``target_px`` wide."""
    by_width = target_px // max(width, 1)
    by_height = (target_px * 3 // 4) // max(height, 1)
    return max(MIN_CELL_PX, min(MAX_CELL_PX, by_width, by_height))


def step_range(scene: Scene, first: int = 0, last: int | None = None, stride: int = 1) -> tuple[int, ...]:
    """Steps ``first..last`` every ``stride``, always ending on ``last``."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    lo = scene.clamp(first)
    hi = scene.clamp(scene.num_steps if last is None else last)
    steps = list(range(lo, hi + 1, stride))
    if steps[-1] != hi:
        steps.append(hi)
    return tuple(steps)


def full_view(scene: Scene, cell: int | None = None, stride: int = 1, target_px: int = TARGET_WIDTH_PX) -> View:
    """The whole map over the whole episode."""
    cell = cell or auto_cell(scene.width, scene.height, target_px)
    return View((0, scene.height), (0, scene.width), step_range(scene, stride=stride), cell)


def label_px(cell: int, agent: int) -> float | None:
    """The font size of ``agent``'s number in a ``cell``-pixel cell, ``None`` where it would not be legible."""
    size = min(cell * 0.5, cell * 1.7 / len(str(agent)))
    return size if cell >= LABEL_MIN_CELL_PX and size >= LABEL_MIN_FONT_PX else None


def region_view(
    scene: Scene, cells: IntArray, steps: tuple[int, ...], margin: int = 4, cell: int | None = None, aspect: float = 1.4
) -> View:
    """A close-up of ``cells`` (``(k, 2)`` row, col) plus ``margin``, widened to about ``aspect``
    width/height where the map allows, over ``steps``."""
    r0, c0 = (int(v) for v in cells.min(axis=0) - margin)
    r1, c1 = (int(v) for v in cells.max(axis=0) + margin + 1)
    rows = _span(r0, r1, int((c1 - c0) / aspect), scene.height)
    cols = _span(c0, c1, int((rows[1] - rows[0]) * aspect), scene.width)
    cell = cell or auto_cell(cols[1] - cols[0], rows[1] - rows[0], 720)
    return View(rows, cols, steps, cell)


def window_view(
    scene: Scene, window: Window, margin: int = 4, lead_in: int = 4, cell: int | None = None, aspect: float = 1.4
) -> View:
    """A close-up of one resolution window: its groups' cells plus ``margin`` (widened to
    about ``aspect`` width/height where the map allows), and ``lead_in`` steps before and after."""
    ids = window.agents() or list(range(scene.num_agents))
    lo, hi = scene.clamp(window.start - lead_in), scene.clamp(window.end + lead_in)
    cells = scene.paths[ids, lo : hi + 1].reshape(-1, 2)
    return region_view(scene, cells, step_range(scene, lo, hi), margin, cell, aspect)


def agent_view(scene: Scene, agent: int, steps: tuple[int, ...], margin: int = 4, cell: int | None = None) -> View:
    """A close-up of the cells ``agent`` visits during ``steps`` (and its goal when it reaches it then).

    Raises:
        ValueError: ``agent`` is not an agent of the scene.
    """
    if not 0 <= agent < scene.num_agents:
        raise ValueError(f"no agent {agent}: the run has agents 0..{scene.num_agents - 1}")
    return region_view(scene, scene.paths[agent, list(steps)], steps, margin, cell)


def around_view(scene: Scene, at: tuple[int, int], steps: tuple[int, ...], margin: int = 4, cell: int | None = None) -> View:
    """A close-up of the cells within ``margin`` of cell ``at`` (row, col), over ``steps``.

    Raises:
        ValueError: ``at`` is outside the map.
    """
    if not (0 <= at[0] < scene.height and 0 <= at[1] < scene.width):
        raise ValueError(f"cell {at} is outside the {scene.height}x{scene.width} map (rows 0..{scene.height - 1}, "
                         f"cols 0..{scene.width - 1})")
    return region_view(scene, np.array([at]), steps, margin, cell)


def _span(lo: int, hi: int, at_least: int, size: int) -> tuple[int, int]:
    """``[lo, hi)`` grown evenly to ``at_least`` cells, then shifted and cut to ``[0, size)``."""
    grow = max(0, at_least - (hi - lo))
    lo, hi = lo - grow // 2, hi + grow - grow // 2
    if lo < 0:
        lo, hi = 0, hi - lo
    if hi > size:
        lo, hi = lo - (hi - size), size
    return (max(0, lo), min(size, hi))


def layout(view: View) -> Layout:
    """Wrap the legend into as many header lines as the view's width needs."""
    width = max(view.width * view.cell, MIN_WIDTH_PX)
    rows: list[tuple[int, ...]] = []
    line: list[int] = []
    used = 0
    for i, (_, label, _) in enumerate(LEGEND):
        need = legend_item_px(label)
        if line and used + need > width:
            rows.append(tuple(line))
            line, used = [], 0
        line.append(i)
        used += need
    rows.append(tuple(line))
    return Layout(view, tuple(rows))


def legend_item_px(label: str) -> int:
    """Estimated width of one legend item (mark, gap, label, spacing)."""
    return 22 + int(FONT_PX * 0.6 * len(label)) + 14


def group_boxes(positions: IntArray, window: Window | None) -> tuple[tuple[int, int, int, int], ...]:
    """Inclusive cell bounding box of each group of ``window`` at these positions."""
    if window is None:
        return ()
    boxes = []
    for group in window.groups:
        cells = positions[list(group)]
        (r0, c0), (r1, c1) = cells.min(axis=0), cells.max(axis=0)
        boxes.append((int(r0), int(c0), int(r1), int(c1)))
    return tuple(boxes)


def caption(scene: Scene, step: int, window: Window | None) -> str:
    """Header text: step counter, and the open window's loop, decider and groups."""
    text = f"step {step}/{scene.num_steps}"
    if window is None:
        return f"{text} · no resolution active"
    groups = len(window.groups)
    return f"{text} · loop {window.loop} · {window.decided_by or '?'} · {groups} group{'s' if groups != 1 else ''}"


def role_list(scene: Scene, window: Window | None) -> tuple[str | None, ...]:
    """Per agent, its role in ``window`` (``None`` outside it or when free)."""
    if window is None:
        return (None,) * scene.num_agents
    return tuple(r if (r := window.roles.get(a)) and r != "free" else None for a in range(scene.num_agents))


def frame_at(scene: Scene, step: int, trail: int = 4) -> Frame:
    """The frame of ``step``; ``trail`` previous positions are kept for the trails."""
    step = scene.clamp(step)
    window = scene.window_at(step)
    positions = scene.positions(step)
    lo = max(0, step - trail)
    trails = scene.paths[:, lo : step + 1]
    if trails.shape[1] < trail + 1:  # pad the start so every frame has the same shape
        pad = np.repeat(trails[:, :1], trail + 1 - trails.shape[1], axis=1)
        trails = np.concatenate([pad, trails], axis=1)
    return Frame(
        step=step,
        positions=positions,
        arrived=scene.arrived[:, step],
        roles=role_list(scene, window),
        boxes=group_boxes(positions, window),
        trails=trails,
        caption=caption(scene, step, window),
    )
