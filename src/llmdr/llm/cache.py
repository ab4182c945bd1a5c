"""An on-disk reply cache (sqlite, standard library) and the ``CachedClient`` wrapper.

Keyed by endpoint, model, messages and sampling parameters: re-running a benchmark makes no
network call and gives the same replies. Default location: ``$LLMDR_CACHE``, else
``$XDG_CACHE_HOME/llmdr``, else ``~/.cache/llmdr``. Only replies are stored (their text with
the key masked by the client): no key, no header, no URL (the endpoint is only hashed).

The cache never ends a run: a file that is corrupt, truncated, of another schema,
unreadable or read-only gives one warning (logger ``llmdr.llm.cache``) and the cache is off
from then on; a reply fetched from the endpoint is returned even when storing it fails.
Several processes may share one file (WAL journal, a busy timeout).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sqlite3
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from llmdr.llm.types import Completion, LLMClient, Message, SamplingParams

CACHE_ENV = "LLMDR_CACHE"
CACHE_FILE = "llm-replies.sqlite3"
BUSY_TIMEOUT_S = 30.0
COLUMNS = ("key", "model", "text", "prompt_tokens", "completion_tokens", "latency_s", "json_mode", "created")
_SCHEMA = """CREATE TABLE IF NOT EXISTS replies (
    key TEXT PRIMARY KEY, model TEXT NOT NULL, text TEXT NOT NULL,
    prompt_tokens INTEGER NOT NULL, completion_tokens INTEGER NOT NULL,
    latency_s REAL NOT NULL, json_mode INTEGER NOT NULL, created REAL NOT NULL)"""

log = logging.getLogger(__name__)


class CacheSchemaError(sqlite3.DatabaseError):
    """The cache file holds a ``replies`` table of another layout."""


def default_cache_dir() -> Path:
    """``$LLMDR_CACHE``, else ``$XDG_CACHE_HOME/llmdr``, else ``~/.cache/llmdr``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "llmdr"


def cache_key(model: str, messages: Sequence[Message], params: SamplingParams, endpoint: str = "") -> str:
    """A sha256 of the endpoint, the model, the messages and the sampling parameters."""
    doc = {"endpoint": endpoint, "model": model, "messages": [dict(m) for m in messages], "params": params.to_dict()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _transient(exc: sqlite3.Error) -> bool:
    """Whether ``exc`` is a lock another connection holds for a moment ("database is locked" / "busy").

    SQLite answers some lock requests at once instead of waiting out the busy timeout (switching the
    journal mode, or a lock upgrade that could deadlock with another process opening the file), so
    those are tried again."""
    text = str(exc).lower()
    return isinstance(exc, sqlite3.OperationalError) and ("locked" in text or "busy" in text)


def _connect(path: Path) -> sqlite3.Connection:
    """Open (or create) the cache file and check its table, trying again while another process holds a
    transient lock (:func:`_transient`) for up to :data:`BUSY_TIMEOUT_S`; raises sqlite3/OS errors."""
    path.parent.mkdir(parents=True, exist_ok=True)
    give_up, pause = time.monotonic() + BUSY_TIMEOUT_S, 0.01
    while True:
        try:
            return _open(path)
        except sqlite3.Error as exc:
            if not _transient(exc) or time.monotonic() + pause > give_up:
                raise
        time.sleep(pause)
        pause = min(2 * pause, 0.5)


def _open(path: Path) -> sqlite3.Connection:
    """One try of :func:`_connect`."""
    db = sqlite3.connect(path, timeout=BUSY_TIMEOUT_S, check_same_thread=False)
    try:
        db.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        if db.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
            db.execute("PRAGMA journal_mode = WAL")
        with db:
            db.execute(_SCHEMA)
        found = tuple(row[1] for row in db.execute("PRAGMA table_info(replies)"))
        if found != COLUMNS:
            raise CacheSchemaError(f"table replies has columns {list(found)}, expected {list(COLUMNS)}")
    except BaseException:
        db.close()
        raise
    return db


class ReplyCache:
    """A sqlite table of replies; safe to share between threads (one connection, one lock).

    Any error reading or writing the file turns the cache off with one warning; ``get``
    then misses and ``put`` does nothing (``usable`` says which).
    """

    def __init__(self, directory: str | Path | None = None) -> None:
        self.path = Path(directory if directory is not None else default_cache_dir()) / CACHE_FILE
        self.problem: str | None = None
        self._lock = threading.Lock()
        self._db: sqlite3.Connection | None = None
        try:
            self._db = _connect(self.path)
        except (sqlite3.Error, OSError) as exc:
            self._disable(exc)

    @property
    def usable(self) -> bool:
        """Whether the cache is still on."""
        return self._db is not None

    def _disable(self, exc: BaseException) -> None:
        """Turn the cache off and warn once (call with the lock held, or from ``__init__``)."""
        if self.problem is not None:
            return
        self.problem = f"{type(exc).__name__}: {exc}"
        log.warning("reply cache %s unusable (%s); continuing without the cache", self.path, self.problem)
        if self._db is not None:
            try:
                self._db.close()
            except sqlite3.Error:
                pass
            self._db = None

    def _run(self, sql: str, args: tuple[Any, ...] = (), commit: bool = False) -> list[Any] | None:
        """Rows of one statement, or ``None`` once the cache is off (an error turns it off)."""
        with self._lock:
            if self._db is None:
                return None
            try:
                if commit:
                    with self._db:
                        return self._db.execute(sql, args).fetchall()
                return self._db.execute(sql, args).fetchall()
            except (sqlite3.Error, OSError) as exc:
                self._disable(exc)
                return None

    def get(self, key: str) -> Completion | None:
        """The stored reply for ``key``, marked ``cached``; ``None`` on a miss or when the cache is off."""
        rows = self._run(
            "SELECT model, text, prompt_tokens, completion_tokens, latency_s, json_mode FROM replies WHERE key = ?", (key,)
        )
        if not rows:
            return None
        model, text, pt, ct, latency, json_mode = rows[0]
        try:
            return Completion(str(text), str(model), int(pt), int(ct), float(latency), 0, True, bool(json_mode))
        except (TypeError, ValueError) as exc:
            with self._lock:
                self._disable(exc)
            return None

    def put(self, key: str, reply: Completion) -> bool:
        """Store (or replace) the reply for ``key``; whether it was stored."""
        row = (key, reply.model, reply.text, reply.prompt_tokens, reply.completion_tokens,
               reply.latency_s, int(reply.json_mode), time.time())
        return self._run("INSERT OR REPLACE INTO replies VALUES (?, ?, ?, ?, ?, ?, ?, ?)", row, commit=True) is not None

    def __len__(self) -> int:
        rows = self._run("SELECT COUNT(*) FROM replies")
        return int(rows[0][0]) if rows else 0

    def close(self) -> None:
        with self._lock:
            if self._db is not None:
                self._db.close()
                self._db = None


class CachedClient:
    """Wraps an :class:`LLMClient`: answers from the cache when it can, stores what it fetches."""

    def __init__(self, inner: LLMClient, cache: ReplyCache) -> None:
        self.inner = inner
        self.cache = cache
        self.model = inner.model
        self.endpoint = str(getattr(inner, "endpoint", "") or "")

    def complete(self, messages: Sequence[Message], params: SamplingParams) -> Completion:
        """A cached reply (``cached=True``, no request), else the inner client's, then stored
        (a failed store is warned about; the reply is returned all the same)."""
        key = cache_key(self.model, messages, params, self.endpoint)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        reply = self.inner.complete(messages, params)
        self.cache.put(key, replace(reply, retries=0))
        return reply

    def close(self) -> None:
        self.inner.close()
        self.cache.close()
