"""The station clock the control loop and the devices share.

A virtual device runs on virtual time, so that a 60 s trial need not take 60 s in a test: with a
``ManualClock`` the control loop advances time by one period per tick (speed 0, as fast as the CPU
allows, or paced at any speed factor), and the virtual participant's plant follows that time. Real devices
use ``MonotonicClock``.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock; only differences are meaningful."""


class MonotonicClock:
    """Wall time from ``time.perf_counter``, for real devices and real-time loops."""

    def now(self) -> float:
        return time.perf_counter()


class ManualClock:
    """Virtual time, advanced explicitly by whoever drives the loop."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> float:
        if dt_s < 0:
            raise ValueError("a clock cannot go back")
        self._t += dt_s
        return self._t
