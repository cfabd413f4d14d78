"""The input side of the safety rules (DESIGN.md section 3): is this tick's force reading usable?

A reading is unusable when none has arrived for longer than 3 sensor periods (and at least 3 loop
periods: a sensor faster than the loop is read once per tick), when it is not a finite number, or when it
lies outside the sensor's range. The monitor only judges; the station decides whether the condition is a
fault (it is while a procedure runs or the output is above zero) and the gate latches it.
"""

from __future__ import annotations

import math

from fesdash.devices.base import ForceSample

#: Range assumed for a sensor that does not state its own (``range_n``), newtons (absolute value).
DEFAULT_FORCE_RANGE_N = 500.0
STALE_PERIODS = 3


class InputMonitor:
    """Tracks the newest force reading and judges staleness, NaN and range on every tick."""

    def __init__(self, sensor_period_s: float, loop_period_s: float, force_range_n: float | None = None,
                 start_s: float = 0.0) -> None:
        self.stale_after_s = STALE_PERIODS * max(float(sensor_period_s), float(loop_period_s))
        self.force_range_n = float(force_range_n) if force_range_n else DEFAULT_FORCE_RANGE_N
        self.last_receipt_s = float(start_s)
        self.latest: ForceSample | None = None
        self.fresh = False

    def restart(self, now_s: float) -> None:
        """Give the sensor a fresh grace period (after opening the devices)."""
        self.last_receipt_s = now_s

    def update(self, sample: ForceSample | None, now_s: float) -> str | None:
        """Take this tick's reading (None: nothing new); return the reason it is unusable, or None."""
        self.fresh = sample is not None
        if sample is not None:
            self.last_receipt_s = now_s
            for name in ("force_n", "force_x_n", "force_y_n", "force_z_n"):
                value = getattr(sample, name)
                if not _finite(value):
                    self.latest = sample
                    return f"The force sensor sent an invalid reading ({name} = {value!r})."
            if abs(sample.force_n) > self.force_range_n:
                self.latest = sample
                return (f"The force reading of {sample.force_n:.1f} N is outside the sensor's range "
                        f"(±{self.force_range_n:g} N).")
            self.latest = sample
            return None
        silent_s = now_s - self.last_receipt_s
        if silent_s > self.stale_after_s + 1e-12:
            return (f"No force reading for {silent_s * 1000:.0f} ms (the limit is "
                    f"{self.stale_after_s * 1000:.0f} ms): check the force sensor and its cable.")
        return None


def _finite(x: object) -> bool:
    try:
        return math.isfinite(x)  # type: ignore[arg-type]
    except TypeError:
        return False
