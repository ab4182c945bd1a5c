"""The results file: JSON Lines, appended one row at a time, readable after any crash.

Rows have a ``kind``: ``bench`` (written when a run starts: the benchmark config, the
expanded sets and columns, detector fall-back notes) and ``episode`` (one finished
episode; see :func:`llmdr.bench.tasks.episode_row` for the fields). Each row is written
with one unbuffered ``write`` as soon as it exists, so killing the run (even with
SIGKILL) loses only the episodes in flight; a line cut off by a kill mid-write is
dropped by :func:`repair` before anything is appended. An episode is identified by its
``key`` (set, instance, column label and run-config hash); when a key appears twice
(an error that was retried) the last row counts.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

EPISODE = "episode"
HEADER = "bench"


def repair(path: Path) -> int:
    """Cut a partial last line (no trailing newline) off ``path``; returns the bytes dropped."""
    if not path.is_file():
        return 0
    size = path.stat().st_size
    if size == 0:
        return 0
    with path.open("rb+") as fh:
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return 0
        pos = size - 1
        chunk = 4096
        while pos > 0:
            start = max(0, pos - chunk)
            fh.seek(start)
            nl = fh.read(pos - start).rfind(b"\n")
            if nl >= 0:
                keep = start + nl + 1
                break
            pos = start
        else:
            keep = 0
        fh.truncate(keep)
        return size - keep


def iter_rows(path: Path) -> Iterator[dict[str, Any]]:
    """Every complete, parseable row of ``path`` in file order (a torn line is skipped)."""
    if not path.is_file():
        return
    with path.open("rb") as fh:
        for line in fh:
            if not line.endswith(b"\n"):
                return
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict):
                yield row


@dataclass
class Results:
    """A results file, read back: its header rows and its episodes (last row per key)."""

    headers: list[dict[str, Any]] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)

    @property
    def header(self) -> dict[str, Any]:
        """The most recent ``bench`` row (``{}`` if none)."""
        return self.headers[-1] if self.headers else {}


def read_results(path: str | Path) -> Results:
    """Read a results file; episodes are de-duplicated by ``key``, keeping the last row."""
    out = Results()
    by_key: dict[str, dict[str, Any]] = {}
    for row in iter_rows(Path(path)):
        if row.get("kind") == HEADER:
            out.headers.append(row)
        elif row.get("kind") == EPISODE:
            by_key.pop(row["key"], None)
            by_key[row["key"]] = row
    out.episodes = list(by_key.values())
    return out


def done_keys(path: Path, retry_errors: bool = False) -> set[str]:
    """Keys already in the file; with ``retry_errors``, rows that hold an error do not count."""
    return {
        row["key"]
        for row in read_results(path).episodes
        if not (retry_errors and row.get("error"))
    }


class ResultsWriter:
    """Appends rows to a results file, one ``os.write`` per row (context manager)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        repair(self.path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, row: dict[str, Any]) -> None:
        """Write one row as one line; it is in the file (the OS's page cache) when this returns."""
        data = (json.dumps(row, separators=(",", ":"), default=_jsonable) + "\n").encode()
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]

    def extend(self, rows: Iterable[dict[str, Any]]) -> None:
        for row in rows:
            self.append(row)

    def close(self) -> None:
        """Flush to disk and close."""
        if self._fd >= 0:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _jsonable(value: Any) -> Any:
    """numpy scalars and arrays, paths: as plain JSON values."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
