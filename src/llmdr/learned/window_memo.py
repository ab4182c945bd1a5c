"""The learned policy's window memo: the outputs of windows already evaluated in an episode, found by their bytes.

A local policy's network maps each agent's window on its own, one row of a batch each, so a window
evaluated once needs no second evaluation, at whatever step and for whichever agent it comes back:
an agent parked on its goal sees the same window step after step, LLMDR's look-ahead is rolled back
when it finds a deadlock and most agents then see again what they saw in it, and an agent that waits
a step sees later what it would have seen earlier. :class:`WindowMemo` keeps the latest distinct
windows evaluated and their outputs (at most :data:`MEMO_BYTES` of windows, a ring: the oldest is
dropped first) and reuses an output only for a window equal to the stored one byte for byte, so the
outputs are those of evaluating every row.

The store's index is a hash table (a 64-bit hash of each window's bytes, linear probing), compiled
when built (``llmdr._lacam.memo_find`` / ``memo_put``); ``LLMDR_NOISE=python`` runs the twin, a
dictionary keyed by the windows' bytes over the same ring: the same windows are found.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType

import numpy as np

from llmdr.native import native

MEMO_BYTES = 64 * 2**20  # windows kept at most (the oldest are dropped first)
MEMO_ROWS = 1 << 17  # and at most this many of them (the hash table has at most twice as many entries)


class WindowMemo:
    """Outputs of the windows evaluated so far, reused for windows equal to one of them byte for byte.

    Args:
        width: the length of an output row (a policy's: 5 actions).
        max_bytes: windows kept at most (0: nothing is kept), and at most :data:`MEMO_ROWS` of them.
            The store is allocated at this size on first use; only the pages that windows are
            written to take memory. Outputs are kept as float64 (any float output exactly).
    """

    def __init__(self, width: int, max_bytes: int = MEMO_BYTES) -> None:
        self.width = int(width)
        self.max_bytes = int(max_bytes)
        self._store: np.ndarray | None = None  # (capacity, row bytes) uint8: the ring of windows
        self._outs = np.zeros((0, self.width))  # (capacity, width) float64: their outputs
        self._slot_hash = np.zeros(0, dtype=np.uint64)  # hash of each slot's window
        self._keys = np.zeros(1, dtype=np.uint64)  # the hash table: hash and slot per entry (-1: empty)
        self._table = np.full(1, -1, dtype=np.int64)
        self._exact: dict[bytes, int] = {}  # the twin's index: window bytes -> slot
        self._size = 0  # slots filled
        self._cursor = 0  # next slot to write

    def clear(self) -> None:
        """Forget every window (the store's memory is kept for the next episode)."""
        self._table.fill(-1)
        self._exact = {}
        self._size = self._cursor = 0

    def __len__(self) -> int:
        return self._size

    def outputs(self, windows: np.ndarray, evaluate: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """``evaluate(windows)`` as float64, with ``evaluate`` run only on the windows not in the memo (in their order).

        Args:
            windows: ``(n, ...)`` one window per row.
            evaluate: rows of windows -> ``(k, width)`` outputs, one row each.
        """
        n = len(windows)
        if not n or self._capacity(windows[0].nbytes) == 0:
            return self._checked(evaluate(windows), n)
        rows = np.ascontiguousarray(windows).reshape(n, -1).view(np.uint8)
        if self._store is None or self._store.shape[1] != rows.shape[1]:
            self._allocate(rows.shape[1])
        module = native("LLMDR_NOISE")
        raw = np.empty((n, self.width))
        hashes, slots, miss = np.zeros(n, dtype=np.uint64), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        k = self._find(module, rows, hashes, slots, raw, miss)
        if k == 0:
            return raw
        if k == n:
            fresh = self._checked(evaluate(windows), n)
            self._put(module, rows, hashes, fresh)
            return fresh
        miss = miss[:k]
        new = windows[miss]
        fresh = self._checked(evaluate(new), k)
        raw[miss] = fresh
        self._put(module, new.reshape(k, -1).view(np.uint8), hashes[miss], fresh)
        return raw

    def index(self, row_bytes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """The compiled index over keys of ``row_bytes`` for a caller that looks keys up itself
        (:meth:`llmdr.observations.ObservationBuilder.observe_known`): ``(store, keys, table, outputs)``;
        ``None`` without room or without the compiled module. Store what it did not find with :meth:`put`."""
        if native("LLMDR_NOISE") is None or self._capacity(row_bytes) == 0:
            return None
        if self._store is None or self._store.shape[1] != row_bytes:
            self._allocate(row_bytes)
        assert self._store is not None
        return self._store, self._keys, self._table, self._outs

    def put(self, rows: np.ndarray, hashes: np.ndarray, outs: np.ndarray) -> None:
        """Store keys (``(k, row_bytes)`` uint8, with the hashes the compiled lookup gave them) and their outputs."""
        self._put(native("LLMDR_NOISE"), rows, hashes, self._checked(outs, len(rows)))

    def _checked(self, out: np.ndarray, n: int) -> np.ndarray:
        out = np.asarray(out, dtype=np.float64)
        if out.shape != (n, self.width):
            raise ValueError(f"window memo: {n} windows gave outputs of shape {out.shape}, expected ({n}, {self.width})")
        return out

    def _capacity(self, row_bytes: int) -> int:
        """Rows of ``row_bytes`` the memo keeps: :data:`MEMO_ROWS`, or fewer within :attr:`max_bytes` (0: none)."""
        return min(MEMO_ROWS, self.max_bytes // max(1, row_bytes))

    def _allocate(self, row_bytes: int) -> None:
        cap = self._capacity(row_bytes)
        self._store = np.empty((cap, row_bytes), dtype=np.uint8)
        self._outs = np.empty((cap, self.width))
        self._slot_hash = np.zeros(cap, dtype=np.uint64)
        size = 1 << int(2 * cap - 1).bit_length()  # a power of two of at least 2 cap
        self._keys = np.zeros(size, dtype=np.uint64)
        self._table = np.full(size, -1, dtype=np.int64)
        self.clear()

    def _find(self, module: ModuleType | None, rows: np.ndarray, hashes: np.ndarray, slots: np.ndarray,
              raw: np.ndarray, miss: np.ndarray) -> int:
        """Fill ``hashes`` (0 in the twin), ``slots`` (an equal stored window's slot, -1: none), ``raw`` (the
        found windows' outputs) and ``miss[:k]`` (the rows not found); returns ``k``."""
        if module is not None:
            return int(module.memo_find(rows, self._store, self._keys, self._table, hashes, slots, self._outs, raw, miss))
        assert self._store is not None
        k = 0
        for i, r in enumerate(rows):
            key = r.tobytes()
            s = self._exact.get(key, -1)
            slots[i] = s if s >= 0 and self._store[s].tobytes() == key else -1
            if slots[i] >= 0:
                raw[i] = self._outs[s]
            else:
                miss[k] = i
                k += 1
        return k

    def _put(self, module: ModuleType | None, rows: np.ndarray, hashes: np.ndarray, outs: np.ndarray) -> None:
        """Store new windows and their outputs at the ring's cursor (the newest ``capacity`` of them)."""
        assert self._store is not None
        cap = len(self._store)
        if len(rows) > cap:
            rows, hashes, outs = rows[-cap:], hashes[-cap:], outs[-cap:]
        slots = np.empty(len(rows), dtype=np.int64)
        if module is not None:
            self._cursor, self._size = module.memo_put(rows, hashes, self._store, self._keys, self._table,
                                                       self._slot_hash, self._cursor, self._size, slots)
        else:
            slots[:] = (self._cursor + np.arange(len(rows))) % cap
            for r, s in zip(rows, slots.tolist()):
                if s < self._size:
                    old = self._store[s].tobytes()
                    if self._exact.get(old) == s:
                        del self._exact[old]
                self._store[s] = r
                self._exact[r.tobytes()] = s
                self._size = min(cap, self._size + 1)
            self._cursor = int((self._cursor + len(rows)) % cap)
        self._outs[slots] = outs
