"""Colours and the legend shared by the SVG, raster and HTML renderers.

Agents are coloured by id (hues spaced by the golden angle, so neighbours in id look
different); roles have fixed colours; everything here is plain RGB tuples or hex strings.
"""

from __future__ import annotations

import colorsys

RGB = tuple[int, int, int]

FREE_CELL: RGB = (255, 255, 255)
OBSTACLE: RGB = (58, 62, 70)
GRID_LINE: RGB = (228, 230, 234)
HEADER_BG: RGB = (244, 244, 246)
TEXT: RGB = (30, 30, 34)
MUTED_TEXT: RGB = (110, 112, 120)
GROUP_OUTLINE: RGB = (224, 32, 32)
ARRIVED_MARK: RGB = (255, 255, 255)

ROLE_COLOURS: dict[str, RGB] = {
    "lead": (245, 167, 0),
    "radiate": (214, 36, 110),
    "yield": (60, 90, 200),
    "planned": (16, 150, 110),
}
"""Role -> badge colour. ``free`` agents get no badge; ``planned`` agents follow a local joint plan."""

ROLE_LETTERS: dict[str, str] = {"lead": "L", "radiate": "R", "yield": "Y", "planned": "P"}

DECIDER_COLOURS: dict[str, RGB] = {"rules": (70, 130, 180), "llm": (230, 120, 20)}
"""Who decided a detection -> its colour on the timeline; others get ``OTHER_DECIDER``."""
OTHER_DECIDER: RGB = (140, 140, 150)

GOLDEN = 0.618033988749895


def agent_colour(agent: int) -> RGB:
    """The colour of agent ``agent``: a saturated hue, distinct from the ids near it."""
    hue = (agent * GOLDEN) % 1.0
    sat = 0.70 if agent % 2 == 0 else 0.55
    val = 0.88 if agent % 3 else 0.72
    r, g, b = colorsys.hsv_to_rgb(hue, sat, val)
    return (round(r * 255), round(g * 255), round(b * 255))



def hex_colour(rgb: RGB) -> str:
    """``(r, g, b)`` as ``#rrggbb``."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def text_colour_on(rgb: RGB) -> RGB:
    """Black or white, whichever reads better on ``rgb``."""
    luma = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
    return (0, 0, 0) if luma > 150 else (255, 255, 255)



LEGEND: tuple[tuple[str, str, RGB], ...] = (
    ("badge", "lead", ROLE_COLOURS["lead"]),
    ("badge", "radiate", ROLE_COLOURS["radiate"]),
    ("badge", "yield", ROLE_COLOURS["yield"]),
    ("badge", "planned", ROLE_COLOURS["planned"]),
    ("outline", "deadlock group", GROUP_OUTLINE),
    ("arrived", "arrived (square)", MUTED_TEXT),
)
"""The legend drawn on every frame: (kind of mark, label, colour)."""
