"""The results file: JSON Lines, appended one row at a time, readable after any crash.

Rows have a ``kind``: ``bench`` (written when a run starts: the benchmark config, the
expanded sets and columns, detector fall-back notes) and ``episode`` (one finished
episode; see :func:`llmdr.bench.tasks.episode_row` for the fields). Each row is written
with one unbuffered ``write`` as soon as it exists, so killing the run (even with
SIGKILL) loses only the episodes in flight; a line cut off by a kill mid-write is
dropped by :func:`repair` before anything is appended. An episode is identified by its
``key`` (set, instance, column label and run-config hash, then the digests of the policy's weights
and of the code); when a key appears twice (an error that was retried), or an episode was run again
with other weights or code (:func:`episode_identity`), the last row counts. Reading skips a malformed line (not
JSON, not a row, an episode without its identity fields) with a warning that names the
file and the line number.

One run writes a results file at a time: :class:`ResultsLock` holds an exclusive
``flock`` on the sidecar ``RESULTS.jsonl.lock`` (which holds the writer's pid) for the
whole run; the kernel releases it when the process ends, also after ``kill -9``.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llmdr.errors import LlmdrError

EPISODE = "episode"
HEADER = "bench"
LOCK_SUFFIX = ".lock"
# An episode row without these (of these types) cannot be counted, resumed or reported.
EPISODE_FIELDS: dict[str, type | tuple[type, ...]] = {
    "key": str, "set": str, "method": str, "instance": int, "success": bool, "steps": (int, float),
}

OnWarning = Callable[[str], None]
_held_locks: set[int] = set()  # lock file descriptors this process holds (closed in forked workers)


class ResultsLockedError(LlmdrError):
    """Another process is writing the results file (the message names its pid)."""


class MalformedRowWarning(UserWarning):
    """A line of a results file was skipped (the message names the file and line)."""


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


def iter_rows(path: Path, on_warning: OnWarning | None = None) -> Iterator[dict[str, Any]]:
    """Every complete, well-formed row of ``path`` in file order.

    Args:
        path: the results file (nothing is yielded if it does not exist).
        on_warning: called with ``"FILE:LINE: what is wrong; skipped"`` for each line that is
            skipped (default: :func:`warnings.warn` with :class:`MalformedRowWarning`). Blank
            lines are skipped silently.

    Returns:
        An iterator over the rows (dicts).
    """
    if not path.is_file():
        return
    warn = on_warning or _warn
    with path.open("rb") as fh:
        for number, line in enumerate(fh, 1):
            if not line.endswith(b"\n"):
                warn(f"{path}:{number}: the last line is cut off (a run killed while writing?); skipped")
                return
            if not line.strip():
                continue
            row, problem = parse_row(line)
            if problem:
                warn(f"{path}:{number}: {problem}; skipped")
            elif row is not None:
                yield row


def parse_row(line: bytes) -> tuple[dict[str, Any] | None, str]:
    """One line as a row, or ``(None, what is wrong)``."""
    try:
        row = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f"{exc.msg} at column {exc.colno}" if isinstance(exc, json.JSONDecodeError) else str(exc)
        return None, f"not JSON ({where})"
    if not isinstance(row, dict):
        return None, f"not a row (a JSON {type(row).__name__}, expected an object)"
    kind = row.get("kind")
    if kind == HEADER:
        return row, ""
    if kind != EPISODE:
        return None, f"unknown row kind {kind!r} (expected {HEADER!r} or {EPISODE!r})"
    for name, types in EPISODE_FIELDS.items():
        value = row.get(name)
        if not isinstance(value, types) or (types is int and isinstance(value, bool)):
            return None, f"episode row with a missing or malformed {name!r} ({value!r})"
    return row, ""


def _warn(message: str) -> None:
    warnings.warn(message, MalformedRowWarning, stacklevel=4)


@dataclass
class Results:
    """A results file, read back: its header rows and its episodes (last row per key)."""

    headers: list[dict[str, Any]] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)

    @property
    def header(self) -> dict[str, Any]:
        """The most recent ``bench`` row (``{}`` if none)."""
        return self.headers[-1] if self.headers else {}


def episode_identity(key: str) -> str:
    """An episode key without its weights and code digests (the ``|w=...`` and ``|c=...`` parts): the same
    identity for the same episode run with other weights or another version of the code."""
    return re.split(r"\|[wc]=", key, maxsplit=1)[0]


def read_results(path: str | Path, on_warning: OnWarning | None = None) -> Results:
    """Read a results file; episodes are de-duplicated by :func:`episode_identity`, keeping the last row: an
    episode run again with new weights or new code replaces the old row.

    Args:
        path: the JSONL results file.
        on_warning: called for each skipped line (see :func:`iter_rows`).

    Returns:
        The header rows and the episodes.
    """
    out = Results()
    by_key: dict[str, dict[str, Any]] = {}
    for row in iter_rows(Path(path), on_warning):
        if row.get("kind") == HEADER:
            out.headers.append(row)
        elif row.get("kind") == EPISODE:
            episode = episode_identity(str(row["key"]))
            by_key.pop(episode, None)
            by_key[episode] = row
    out.episodes = list(by_key.values())
    return out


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


# -- one writer at a time ----------------------------------------------------------------------
def lock_path(path: str | Path) -> Path:
    """The lock file of a results file: ``RESULTS.jsonl.lock`` beside it."""
    p = Path(path)
    return p.with_name(p.name + LOCK_SUFFIX)


class ResultsLock:
    """An exclusive lock on a results file for one run (context manager).

    ``acquire`` takes a non-blocking ``flock`` on :func:`lock_path` and writes this
    process's pid into it; if another process holds it, :class:`ResultsLockedError`
    names that pid. ``release`` removes the lock file and unlocks. A process killed
    with SIGKILL leaves the file behind, unlocked: the next run takes it over.
    """

    def __init__(self, results: str | Path) -> None:
        self.results = Path(results)
        self.path = lock_path(results)
        self._fd = -1

    def acquire(self) -> ResultsLock:
        """Take the lock (raises :class:`ResultsLockedError` at once if it is held); creates missing folders."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while self._fd < 0:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_pid(fd)
                os.close(fd)
                raise ResultsLockedError(
                    f"{self.results} is being written by another llmdr bench (pid {holder}); "
                    "wait for it to finish, or write to another results file"
                ) from None
            if _same_file(fd, self.path):
                self._fd = fd
            else:  # the holder removed it between our open and flock: take the new file
                os.close(fd)
        os.ftruncate(self._fd, 0)
        os.write(self._fd, f"{os.getpid()}\n".encode())
        _held_locks.add(self._fd)
        return self

    def release(self) -> None:
        """Remove the lock file and unlock (a no-op if not held)."""
        if self._fd < 0:
            return
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        _held_locks.discard(self._fd)
        os.close(self._fd)
        self._fd = -1

    def __enter__(self) -> ResultsLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def close_inherited_locks() -> None:
    """In a forked worker: close the lock descriptors copied from the parent (the parent keeps the lock),
    so that a worker outliving its parent cannot keep the results file locked."""
    for fd in list(_held_locks):
        try:
            os.close(fd)
        except OSError:
            pass
    _held_locks.clear()


def _read_pid(fd: int) -> str:
    """The pid written in a lock file (``unknown`` while its holder has not written it yet)."""
    text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    return text if text.isdigit() else "unknown"


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` still names the file open as ``fd``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    fst = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (fst.st_dev, fst.st_ino)
