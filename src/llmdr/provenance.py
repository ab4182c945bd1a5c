"""Provenance: a digest of the code that produces episodes, for results that say which code made them.

A results file outlives the code that wrote it. The bench writes :func:`code_fingerprint` into every
episode's key and row, so a file resumed after the code changed runs its episodes again instead of
counting rows of two versions in one column, and the report says when a column still mixes them.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
SOURCE_SUFFIXES = (".py", ".c")
PRESENTATION = ("cli/", "render/", "bench/report.py", "bench/plots.py", "bench/paper_tables.py")
"""Package paths that only present results (commands, pictures, tables): a change there does not change an episode."""


def source_files(root: Path = PACKAGE) -> list[Path]:
    """The package's source files that decide what an episode does, in a fixed order."""
    out = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.suffix in SOURCE_SUFFIXES and path.is_file() and not rel.startswith(PRESENTATION):
            out.append(path)
    return out


def source_digest(root: Path = PACKAGE) -> str:
    """A 12-digit digest of the :func:`source_files` under ``root``: their names and contents."""
    digest = hashlib.sha256()
    for path in source_files(root):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:12]


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """The installed package's :func:`source_digest`, computed once per process."""
    return source_digest()
