"""A circuit breaker: after consecutive transport failures, stop calling an endpoint for a while.

States: *closed* (requests go out; failures are counted), *open* (no request at all until
the cool-down has passed) and *half-open* (one trial request; success closes the breaker,
failure opens it again with twice the cool-down, up to ``max_cooldown``). A dead endpoint
then costs a few failed attempts once, not a full retry sequence per window.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

CLOSED, OPEN, HALF_OPEN = "closed", "open", "half-open"


class CircuitBreaker:
    """Counts consecutive failed attempts of one endpoint; thread-safe.

    Args:
        threshold: consecutive failures that open the breaker.
        cooldown: seconds it stays open the first time.
        max_cooldown: the cap on the doubled cool-down after failed trials.
        clock: the time source (monotonic seconds).
    """

    def __init__(
        self, threshold: int = 3, cooldown: float = 30.0, max_cooldown: float = 600.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if threshold < 1:
            raise ValueError(f"breaker threshold must be >= 1, got {threshold}")
        if cooldown < 0 or max_cooldown < cooldown:
            raise ValueError(f"breaker cool-down must be in [0, max_cooldown], got {cooldown}")
        self.threshold = threshold
        self.base_cooldown = cooldown
        self.max_cooldown = max_cooldown
        self.cooldown = cooldown
        self.opened = 0  # how many times it has opened
        self._clock = clock
        self._failures = 0
        self._state = CLOSED
        self._opened_at = 0.0
        self._lock = threading.Lock()

    @property
    def state(self) -> str:
        """``closed``, ``open`` or ``half-open``."""
        with self._lock:
            return self._state

    def allow(self) -> bool:
        """Whether a request may go out now; after the cool-down the first caller gets the trial."""
        with self._lock:
            if self._state == CLOSED:
                return True
            if self._state == OPEN and self._clock() - self._opened_at >= self.cooldown:
                self._state = HALF_OPEN
                return True
            return False

    def remaining(self) -> float:
        """Seconds until the next trial (0 when closed)."""
        with self._lock:
            if self._state == CLOSED:
                return 0.0
            return max(0.0, self.cooldown - (self._clock() - self._opened_at))

    def success(self) -> None:
        """The endpoint answered: close the breaker and reset the count and the cool-down."""
        with self._lock:
            self._state, self._failures, self.cooldown = CLOSED, 0, self.base_cooldown

    def failure(self, trip: bool = False) -> bool:
        """Record a failed attempt (``trip``: open at once, e.g. after a timeout); whether it is open now."""
        with self._lock:
            self._failures += 1
            if self._state == HALF_OPEN:
                self.cooldown = min(self.max_cooldown, self.cooldown * 2.0)
                self._open()
            elif self._state == CLOSED and (trip or self._failures >= self.threshold):
                self._open()
            return self._state == OPEN

    def _open(self) -> None:
        self._state = OPEN
        self._opened_at = self._clock()
        self.opened += 1
