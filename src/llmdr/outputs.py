"""Checking output paths before a run starts, so that a bad ``--out`` fails up front.

A long run must not end with "cannot write": every output path a command will write is
checked first (not a directory, a supported suffix, a parent that exists or can be created
and is writable). Nothing is created here except missing parent directories.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from llmdr.errors import LlmdrError


class OutputPathError(LlmdrError, ValueError):
    """An output path cannot be written (a directory, unwritable, or an unsupported suffix)."""


def check_output_path(path: str | Path, suffixes: Iterable[str] | None = None, what: str = "output") -> Path:
    """Raise :class:`OutputPathError` unless ``path`` can be written as a file.

    Args:
        path: the file a command will write.
        suffixes: accepted suffixes (``.json``, ``.svg``, ...); ``None`` accepts any.
        what: the option's name for the message (``--out``, ``--trace``).

    Returns:
        ``path`` as a :class:`Path`.
    """
    p = Path(path)
    allowed = tuple(s.lower() for s in suffixes) if suffixes is not None else None
    if allowed is not None and p.suffix.lower() not in allowed:
        raise OutputPathError(f"{what} {p}: unsupported suffix {p.suffix or '(none)'!r}; use one of {', '.join(allowed)}")
    if p.is_dir():
        raise OutputPathError(f"{what} {p} is a directory; give a file name")
    parent = _existing_parent(p.parent)
    if not parent.is_dir():
        raise OutputPathError(f"{what} {p}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {p}: {parent} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputPathError(f"{what} {p} exists and is not writable")
    return p


def _existing_parent(p: Path) -> Path:
    """The nearest ancestor of ``p`` (itself included) that exists."""
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p
