"""An on-disk reply cache (sqlite, standard library) and the ``CachedClient`` wrapper.

Keyed by model, messages and sampling parameters: re-running a benchmark makes no
network call and gives the same replies. Default location: ``$LLMDR_CACHE``, else
``$XDG_CACHE_HOME/llmdr``, else ``~/.cache/llmdr``. Only replies are stored: no key, no header.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from llmdr.llm.types import Completion, LLMClient, Message, SamplingParams

CACHE_ENV = "LLMDR_CACHE"
CACHE_FILE = "llm-replies.sqlite3"
_SCHEMA = """CREATE TABLE IF NOT EXISTS replies (
    key TEXT PRIMARY KEY, model TEXT NOT NULL, text TEXT NOT NULL,
    prompt_tokens INTEGER NOT NULL, completion_tokens INTEGER NOT NULL,
    latency_s REAL NOT NULL, json_mode INTEGER NOT NULL, created REAL NOT NULL)"""


def default_cache_dir() -> Path:
    """``$LLMDR_CACHE``, else ``$XDG_CACHE_HOME/llmdr``, else ``~/.cache/llmdr``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "llmdr"


def cache_key(model: str, messages: Sequence[Message], params: SamplingParams) -> str:
    """A sha256 of the model, the messages and the sampling parameters."""
    doc = {"model": model, "messages": [dict(m) for m in messages], "params": params.to_dict()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class ReplyCache:
    """A sqlite table of replies; safe to share between threads (one connection, one lock)."""

    def __init__(self, directory: str | Path | None = None) -> None:
        self.path = Path(directory if directory is not None else default_cache_dir()) / CACHE_FILE
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, timeout=30.0, check_same_thread=False)
        with self._lock, self._db:
            self._db.execute(_SCHEMA)

    def get(self, key: str) -> Completion | None:
        """The stored reply for ``key``, marked ``cached``; ``None`` on a miss."""
        with self._lock:
            row = self._db.execute(
                "SELECT model, text, prompt_tokens, completion_tokens, latency_s, json_mode FROM replies WHERE key = ?",
                (key,),
            ).fetchone()
        if row is None:
            return None
        model, text, pt, ct, latency, json_mode = row
        return Completion(text, model, int(pt), int(ct), float(latency), 0, True, bool(json_mode))

    def put(self, key: str, reply: Completion) -> None:
        """Store (or replace) the reply for ``key``."""
        with self._lock, self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO replies VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (key, reply.model, reply.text, reply.prompt_tokens, reply.completion_tokens,
                 reply.latency_s, int(reply.json_mode), time.time()),
            )

    def __len__(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM replies").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            self._db.close()


class CachedClient:
    """Wraps an :class:`LLMClient`: answers from the cache when it can, stores what it fetches."""

    def __init__(self, inner: LLMClient, cache: ReplyCache) -> None:
        self.inner = inner
        self.cache = cache
        self.model = inner.model

    def complete(self, messages: Sequence[Message], params: SamplingParams) -> Completion:
        """A cached reply (``cached=True``, no request), else the inner client's, then stored."""
        key = cache_key(self.model, messages, params)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        reply = self.inner.complete(messages, params)
        self.cache.put(key, replace(reply, retries=0))
        return reply

    def close(self) -> None:
        self.inner.close()
        self.cache.close()
