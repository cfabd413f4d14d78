"""The input side of the safety rules (DESIGN.md section 3): is this tick's force reading usable?

A reading is unusable when it is not a finite number, when it lies outside the sensor's range, or when the
newest one is too old: **staleness is judged on the data's own time**, the moment the newest sample was
taken (``ForceSample.t_s``, the sensor's own timestamp on the station clock; a serial sensor dates it from
its firmware clock and never after it arrived, ``devices.line_protocol.sensor.StationTime``), not on the
tick that got round to reading it. The age of the newest sample, ``now - t_s``, may not exceed

    stale_after_s = STALE_PERIODS x max(sensor period, loop period)   samples lost or late in a row
                    + 1 loop period                                    a sample taken just after a tick
                                                                       is read at the next one
                    + TRANSPORT_ALLOWANCE_S                            the way from the sensor's clock to
                                                                       the tick (USB transfers, the kernel's
                                                                       tty work, a USB-serial chip's buffer)

which is 30 + 10 + 10 = 50 ms at the default 100 Hz sensor and loop. The guarantee that follows: a sensor
that really goes silent (unplugged, cable cut, firmware hung) is stopped on the first tick after its newest
sample is ``stale_after_s`` old, that is at most ``stale_after_s + 1 loop period`` after that sample was
taken (60 ms at 100 Hz); a tick late by up to the late-tick limit (3 periods, a fault of its own beyond) adds
at most that much: 90 ms, within the 100 ms the station promises (docs/safety.md, "Staleness and lateness").
A sample's time is never taken as later than the tick that reads it (a sensor clock ahead of the station's
cannot make a reading look fresh), so the rule is never weaker than "no sample received for
``stale_after_s``"; unlike that rule it also catches a sensor whose samples keep arriving but arrive old.

The monitor only judges; the station decides whether the condition is a fault (it is while a procedure runs
or the output is above zero) and the gate latches it.
"""

from __future__ import annotations

import math

from fesdash.devices.base import ForceSample
from fesdash.runtime.loop import LatenessStats

#: Range assumed for a sensor that does not state its own (``range_n``), newtons (absolute value).
DEFAULT_FORCE_RANGE_N = 500.0
STALE_PERIODS = 3
#: The way from the sensor's clock to the tick (see the module's docstring). Measured on the emulated line
#: sensor over a pseudo-terminal with the kernel's tty work raised (``devices.serial_port.TTY_WORK``):
#: p99.9 of 1.4 to 2.6 ms under a browser, a busy process and a loaded machine; a USB full-speed CDC
#: device (the line protocol's microcontrollers) adds 1 ms frames. Not covered: an FTDI adapter left at its
#: 16 ms latency timer (docs/hardware.md says to set it to 1 ms).
TRANSPORT_ALLOWANCE_S = 0.010
#: What the station promises for a sensor that really goes silent (docs/safety.md).
SILENCE_DEADLINE_S = 0.100


def stale_after_s(sensor_period_s: float, loop_period_s: float) -> float:
    """The largest age of the newest force sample that is still usable (see the module's docstring)."""
    h = float(loop_period_s)
    return STALE_PERIODS * max(float(sensor_period_s), h) + h + TRANSPORT_ALLOWANCE_S


class InputMonitor:
    """Tracks the newest force reading and judges its age, NaN and range on every tick.

    ``age_stats`` holds the age of the newest sample at every tick (what the controller acted on), for
    the loop's figures; it costs one histogram update per tick.
    """

    def __init__(self, sensor_period_s: float, loop_period_s: float, force_range_n: float | None = None,
                 start_s: float = 0.0) -> None:
        self.stale_after_s = stale_after_s(sensor_period_s, loop_period_s)
        self.force_range_n = float(force_range_n) if force_range_n else DEFAULT_FORCE_RANGE_N
        #: when the newest data was taken (or the start of the grace period after opening the devices)
        self.newest_s = float(start_s)
        self.latest: ForceSample | None = None
        self.fresh = False
        self.age_stats = LatenessStats()

    def restart(self, now_s: float) -> None:
        """Give the sensor a fresh grace period (after opening the devices)."""
        self.newest_s = now_s

    def age_s(self, now_s: float) -> float:
        """How old the newest data is at ``now_s``."""
        return now_s - self.newest_s

    def update(self, sample: ForceSample | None, now_s: float) -> str | None:
        """Take this tick's reading (None: nothing new); return the reason it is unusable, or None."""
        self.fresh = sample is not None
        if sample is not None:
            self.latest = sample
            t = sample.t_s
            if not _finite(t):
                return f"The force sensor sent an invalid reading (t_s = {t!r})."
            # never later than now: a timestamp ahead of the station's clock counts as "arrived now"
            taken = min(float(t), now_s)
            if taken > self.newest_s:
                self.newest_s = taken
            for name in ("force_n", "force_x_n", "force_y_n", "force_z_n"):
                value = getattr(sample, name)
                if not _finite(value):
                    return f"The force sensor sent an invalid reading ({name} = {value!r})."
            if abs(sample.force_n) > self.force_range_n:
                return (f"The force reading of {sample.force_n:.1f} N is outside the sensor's range "
                        f"(±{self.force_range_n:g} N).")
        age = now_s - self.newest_s
        self.age_stats.record(age if age > 0.0 else 0.0)
        if age > self.stale_after_s + 1e-12:
            return (f"No force reading for the last {age * 1000:.0f} ms (the newest sample is that old; the "
                    f"limit is {self.stale_after_s * 1000:.0f} ms): check the force sensor and its cable.")
        return None

    def age_json(self) -> dict:
        """The newest sample's age at the ticks so far: p50, p99 and max in ms, and the limit."""
        p50, p99 = self.age_stats.percentiles_s((50, 99))
        return {"ticks": self.age_stats.ticks, "p50_ms": round(p50 * 1e3, 3),
                "p99_ms": round(p99 * 1e3, 3), "max_ms": round(self.age_stats.max_s * 1e3, 3),
                "limit_ms": round(self.stale_after_s * 1e3, 3)}


def _finite(x: object) -> bool:
    try:
        return math.isfinite(x)  # type: ignore[arg-type]
    except TypeError:
        return False
