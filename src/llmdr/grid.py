"""Grids and MovingAI ``.map`` files.

A :class:`Grid` is an immutable boolean obstacle array of shape ``(height, width)``
indexed ``[row, col]``. MovingAI maps mark blocked cells with ``@ T O W`` and free
cells with ``. G S``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from llmdr.errors import MapFormatError
from llmdr.types import BoolArray, Coord

BLOCKED_CHARS = frozenset("@TOW")
FREE_CHARS = frozenset(".GS")
_BLOCKED_CODES = np.array(sorted(ord(ch) for ch in BLOCKED_CHARS), dtype=np.uint32)
_FREE_CODES = np.array(sorted(ord(ch) for ch in FREE_CHARS), dtype=np.uint32)


@dataclass(frozen=True, eq=False)
class Grid:
    """A 4-connected grid map.

    Attributes:
        obstacles: ``(height, width)`` bool array, True where blocked. Read-only.
        name: a label for results and pictures.
    """

    obstacles: BoolArray
    name: str = "grid"
    _key: bytes = field(init=False, repr=False)

    def __post_init__(self) -> None:
        obs = np.array(self.obstacles, dtype=bool)
        if obs.ndim != 2 or obs.size == 0:
            raise MapFormatError(f"grid {self.name!r}: expected a non-empty 2-D array, got shape {obs.shape}")
        obs.setflags(write=False)
        object.__setattr__(self, "obstacles", obs)
        object.__setattr__(self, "_key", hashlib.sha1(obs.tobytes() + bytes(str(obs.shape), "ascii")).digest())

    @property
    def height(self) -> int:
        return int(self.obstacles.shape[0])

    @property
    def width(self) -> int:
        return int(self.obstacles.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def key(self) -> bytes:
        """Bytes identifying the obstacle layout (for caches)."""
        return self._key

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Grid) and self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    def in_bounds(self, cell: Coord) -> bool:
        return 0 <= cell[0] < self.height and 0 <= cell[1] < self.width

    def is_free(self, cell: Coord) -> bool:
        """True when ``cell`` is inside the map and not an obstacle."""
        return self.in_bounds(cell) and not bool(self.obstacles[cell[0], cell[1]])

    def to_rows(self) -> list[str]:
        """Rows of ``.`` (free) and ``@`` (blocked)."""
        chars = np.where(self.obstacles, np.uint8(ord("@")), np.uint8(ord(".")))
        return [row.tobytes().decode("ascii") for row in chars]

    @classmethod
    def from_rows(cls, rows: list[str], name: str = "grid", source: str = "<rows>") -> Grid:
        """Build a grid from rows of map characters; errors name ``source`` and the row."""
        if not rows:
            raise MapFormatError(f"{source}: the map has no rows")
        width = len(rows[0])
        for r, row in enumerate(rows):
            if len(row) != width:
                raise MapFormatError(f"{source}: row {r} has {len(row)} cells, expected {width}")
        codes = np.frombuffer("".join(rows).encode("utf-32-le"), dtype=np.uint32)  # one code point per cell
        blocked = np.isin(codes, _BLOCKED_CODES)
        unknown = ~blocked & ~np.isin(codes, _FREE_CODES)
        if unknown.any():
            r, c = divmod(int(np.argmax(unknown)), width)
            raise MapFormatError(f"{source}: row {r}, col {c}: unknown map character {rows[r][c]!r}")
        return cls(blocked.reshape(len(rows), width), name=name)


def parse_map(text: str, source: str = "<map>", name: str | None = None) -> Grid:
    """Parse the text of a MovingAI ``.map`` file.

    Args:
        text: the file's contents (``type``, ``height``, ``width``, ``map`` header, then rows).
        source: the file name used in error messages.
        name: the grid's name (defaults to the file stem).

    Returns:
        The grid. Raises :class:`MapFormatError` naming the file and line on bad input.
    """
    lines = text.splitlines()
    header: dict[str, str] = {}
    body_start = None
    for i, line in enumerate(lines):
        parts = line.strip().split()
        if not parts:
            continue
        if parts[0].lower() == "map":
            body_start = i + 1
            break
        if len(parts) != 2:
            raise MapFormatError(f"{source}, line {i + 1}: expected 'key value' in the header, got {line!r}")
        header[parts[0].lower()] = parts[1]
    if body_start is None:
        raise MapFormatError(f"{source}: no 'map' line ending the header")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError) as exc:
        raise MapFormatError(f"{source}: header needs integer 'height' and 'width' ({exc})") from None
    rows = [ln.rstrip("\r\n") for ln in lines[body_start:]]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != height:
        raise MapFormatError(f"{source}: header says height {height} but the map has {len(rows)} rows")
    for r, row in enumerate(rows):
        if len(row) != width:
            raise MapFormatError(
                f"{source}, line {body_start + r + 1}: row has {len(row)} cells, header says width {width}"
            )
    stem = name or Path(source).stem
    try:
        return Grid.from_rows(rows, name=stem, source=source)
    except MapFormatError as exc:
        raise MapFormatError(f"{exc} (map body starts at line {body_start + 1})") from None


def read_map(path: str | Path) -> Grid:
    """Read a MovingAI ``.map`` file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise MapFormatError(f"{p}: cannot read map file ({exc.strerror})") from None
    return parse_map(text, source=str(p), name=p.stem)


def format_map(grid: Grid) -> str:
    """The MovingAI ``.map`` text of a grid (``@`` blocked, ``.`` free)."""
    head = f"type octile\nheight {grid.height}\nwidth {grid.width}\nmap\n"
    return head + "\n".join(grid.to_rows()) + "\n"


def write_map(grid: Grid, path: str | Path) -> None:
    """Write a grid as a MovingAI ``.map`` file."""
    Path(path).write_text(format_map(grid))
