"""Failed log-ins are counted per (user name, address) in a sliding window; past the limit, log-ins for
that pair are refused until the oldest failure leaves the window. In memory: one web process per station."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable


class LoginRateLimiter:
    def __init__(self, max_failures: int, window_s: float, clock: Callable[[],
                                                                           float] = time.monotonic) -> None:
        self.max_failures = max_failures
        self.window_s = window_s
        self._clock = clock
        self._failures: dict[tuple[str, str], deque[float]] = {}
        self._lock = threading.Lock()

    def _prune(self, key: tuple[str, str], now: float) -> deque[float]:
        q = self._failures.setdefault(key, deque())
        while q and now - q[0] >= self.window_s:
            q.popleft()
        return q

    def retry_after_s(self, username: str, ip: str) -> float:
        """0 if a log-in may be tried now, else the seconds until one may."""
        key = (username.lower(), ip)
        with self._lock:
            now = self._clock()
            q = self._prune(key, now)
            if len(q) < self.max_failures:
                return 0.0
            return max(0.0, self.window_s - (now - q[0]))

    def failed(self, username: str, ip: str) -> None:
        key = (username.lower(), ip)
        with self._lock:
            self._prune(key, self._clock()).append(self._clock())
            if len(self._failures) > 10_000:  # bound memory against a flood of names
                self._failures = {k: v for k, v in self._failures.items() if v}

    def succeeded(self, username: str, ip: str) -> None:
        with self._lock:
            self._failures.pop((username.lower(), ip), None)
