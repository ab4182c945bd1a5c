"""The LLM trace file: JSONL, one object per detection window, read line by line.

The LLM detector writes it (:class:`llmdr.llm.trace.TraceWriter`, format
``llmdr-llm-trace/1``); the viewer and the tests read it back with :func:`read_jsonl`, the
one reader of such files. A line that is not a JSON object is never silently dropped: it
is returned in ``skipped`` with its line number and the reason.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TRACE_FORMAT = "llmdr-llm-trace/1"


@dataclass(frozen=True)
class JsonlRead:
    """The records of a JSONL file, and the lines that could not be read.

    Attributes:
        records: ``(line number, object)`` per readable line, in file order.
        skipped: ``(line number, reason)`` per line that is not a JSON object.
    """

    records: tuple[tuple[int, dict[str, Any]], ...]
    skipped: tuple[tuple[int, str], ...] = ()


def read_jsonl(path: str | Path) -> JsonlRead:
    """Read a JSONL file; blank lines are ignored, unreadable ones listed in ``skipped``."""
    records, skipped = [], []
    for number, raw in enumerate(Path(path).read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
        except json.JSONDecodeError as exc:
            skipped.append((number, f"not JSON: {exc.msg}"))
            continue
        if not isinstance(obj, dict):
            skipped.append((number, f"expected an object, got {type(obj).__name__}"))
            continue
        records.append((number, obj))
    return JsonlRead(tuple(records), tuple(skipped))
