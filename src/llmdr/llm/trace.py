"""JSONL traces: one line per window the LLM detector was asked about.

Record (``llmdr-llm-trace/1``)::

    {"format", "time", "step": env step of the window, "model", "prompt_version": "name@hash",
     "scope": "fleet" | "neighbourhood", "candidates": [ids in the window],
     "sent": [ids the gate sends (split by the scope)],
     "messages": [the chat messages of the first request], "reply": the last reply's text,
     "groups": [the answer used], "decided_by": "llm" | "gate:rules" | "scope:neighbourhood" |
     "fallback:rules" | "fallback:none" | "llm+fallback:rules" (some neighbourhoods fell back) | ...,
     "rules": [the rule engine's groups for the same window], "failure": why it fell back, or null,
     "exchanges": [{"kind": "ask" | "repair", "neighbourhood": index, "request" (repair only), "reply",
                    "error", "cached", "retries", "latency_s", "prompt_tokens", "completion_tokens", "json_mode"}],
     "neighbourhoods": [{"agents": [ids in its prompt], "groups", "decided_by", "failure"}],
     "llm_calls", "prompt_tokens", "completion_tokens", "cost_usd", "cache_hits", "retries",
     "repairs", "fallbacks", "breaker_open", "gated", "disagreements", "latency_s", "prompts"}

Every string is passed through :func:`~llmdr.llm.redact.redact_obj` before it is written.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any

from llmdr.llm.redact import redact_obj
from llmdr.tracefile import TRACE_FORMAT, read_jsonl


class TraceWriter:
    """Appends records to a JSONL file; safe to share between threads. The file opens on first write."""

    def __init__(self, path: str | Path, secrets: Iterable[str] = ()) -> None:
        self.path = Path(path)
        self.secrets = tuple(secrets)
        self._lock = threading.Lock()
        self._file: IO[str] | None = None

    def write(self, record: Mapping[str, Any]) -> None:
        """Append one record (with ``format``), flushed at once."""
        line = json.dumps(redact_obj({"format": TRACE_FORMAT, **record}, self.secrets), separators=(",", ":"))
        with self._lock:
            if self._file is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = self.path.open("a", encoding="utf-8")
            self._file.write(line + "\n")
            self._file.flush()

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def read_trace(path: str | Path) -> list[dict[str, Any]]:
    """All records of a trace file; raises :class:`ValueError` naming the first unreadable line."""
    read = read_jsonl(path)
    if read.skipped:
        line, reason = read.skipped[0]
        raise ValueError(f"{path}:{line}: {reason}")
    return [obj for _, obj in read.records]
