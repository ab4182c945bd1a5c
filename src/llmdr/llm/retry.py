"""Retry timing: exponential backoff with jitter, and the server's ``Retry-After``."""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from email.utils import parsedate_to_datetime

RETRY_STATUSES = frozenset({408, 409, 429, 500, 502, 503, 504})


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how long to wait before asking again.

    Attributes:
        max_retries: retries after the first attempt (0 = try once).
        base_delay: seconds before the first retry; doubled for each further one.
        max_delay: the cap on one computed backoff.
        max_retry_after: the cap on a server's ``Retry-After`` (seconds).
        jitter: the random share of each backoff, in ``[0, 1]``: delay * (1 - jitter * U(0, 1)).
    """

    max_retries: int = 4
    base_delay: float = 0.5
    max_delay: float = 20.0
    max_retry_after: float = 60.0
    jitter: float = 0.5

    def __post_init__(self) -> None:
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")
        if self.base_delay < 0 or self.max_delay < 0 or self.max_retry_after < 0:
            raise ValueError("retry delays must be >= 0")
        if not 0.0 <= self.jitter <= 1.0:
            raise ValueError(f"jitter must be in [0, 1], got {self.jitter}")


def retry_after_seconds(headers: Mapping[str, str] | None, now: float | None = None) -> float | None:
    """The wait a server asks for: ``retry-after-ms``, ``retry-after`` in seconds, or an HTTP date.

    Returns ``None`` when there is no usable header.
    """
    if not headers:
        return None
    lower = {k.lower(): v for k, v in headers.items()}
    for name, scale in (("retry-after-ms", 0.001), ("retry-after", 1.0)):
        raw = lower.get(name)
        if raw is None:
            continue
        try:
            return max(0.0, float(raw) * scale)
        except ValueError:
            pass
    raw = lower.get("retry-after")
    if raw is None:
        return None
    try:
        when = parsedate_to_datetime(raw).timestamp()
    except (TypeError, ValueError, IndexError):
        return None
    return max(0.0, when - (time.time() if now is None else now))


class Backoff:
    """Computes the wait before retry ``attempt`` (0-based); thread-safe."""

    def __init__(self, policy: RetryPolicy, seed: int | None = None) -> None:
        self.policy = policy
        self._rng = random.Random(seed)
        self._lock = threading.Lock()

    def delay(self, attempt: int, retry_after: float | None = None) -> float:
        """``Retry-After`` (capped) when given, else ``base * 2**attempt`` (capped) less a random share."""
        p = self.policy
        if retry_after is not None:
            return min(retry_after, p.max_retry_after)
        with self._lock:
            u = self._rng.random()
        return min(p.max_delay, p.base_delay * 2.0**attempt) * (1.0 - p.jitter * u)
