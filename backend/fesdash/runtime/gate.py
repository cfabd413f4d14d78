"""The safety gate: the only way to a stimulator (DESIGN.md section 3).

Every tick the control loop hands the gate the active procedure's command (or ``None`` when no procedure
is stimulating); the gate decides what reaches the person and writes it. Nothing else in the code base
calls ``Stimulator.write``. In order, each tick:

1. A latched emergency stop or fault writes zero, whatever was asked, until an explicit ``release``.
2. A command that is not a finite number is a fault (zero at once); a negative command becomes zero.
3. A normal stop ramps down: the output may not exceed a level that falls linearly from where it was to
   zero in ``ramp_down_s`` (about 1 s).
4. The ceiling: the lowest of the device's range, the participant's tolerated maximum from this session's
   max-voltage test (during the test itself, the test's own ceiling), the clinician's cap and, for a
   current-controlled device with a known electrode area, the charge-density limit (2 mA/cm^2, RehaStim2
   manual). With none of the middle two known, the ceiling is zero: nothing is stimulated before the
   participant's tolerance is known, except the max-voltage test under its own ceiling.
5. Increases are slew-limited (``slew_per_s``); decreases never are (going down is always safe).
6. The session's stimulation time is counted; once it reaches the limit the output is ramped down and held
   at zero.

Then the value is written and the device's keep-alive is fed, from this tick, so that a loop that hangs
stops feeding it and the device stops by itself. A failing write or keep-alive is a fault.

All methods are called from the control thread only (the e-stop request of another thread or process
reaches it through the control process's e-stop channel, which is read ahead of everything else). No
method takes a lock, waits for a device or touches a database: ``estop`` calls ``Stimulator.stop``, which
must never block, and latches.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from fesdash.devices.base import Stimulator
from fesdash.runtime import events as ev

#: Charge-density limit for surface electrodes, mA per cm^2 of electrode (RehaStim2 manual).
MAX_CURRENT_DENSITY_MA_PER_CM2 = 2.0
#: Default slew limit: the device's whole range in this many seconds at the fastest (400 %/s on a 0-100 %
#: device, 4 % per tick at 100 Hz): no jump from rest to a high intensity. It has a cost for closed-loop
#: control: the limit clips only rises, so it biases a controller's tick-to-tick jitter down. The design
#: therefore knows it (``science.tuning``'s ``slew_per_s``, the open session's value): the hybrid ADRC
#: tuned for 0.25 s has a median mean error of 0.11 N on the paper's 10 N step through it, against
#: 0.17 N for the design tuned without a limit. Safety first: the default stays at 0.25 s; ``slew_per_s``
#: sets another.
DEFAULT_FULL_RANGE_RISE_S = 0.25
DEFAULT_RAMP_DOWN_S = 1.0
#: Default maximum stimulation time of one session (time with a non-zero output), seconds.
DEFAULT_MAX_STIMULATION_S = 1800.0
#: The highest maximum stimulation time a clinician may set for one session (3 h of stimulation is far
#: beyond any session of the protocol; a larger number would mean no dose limit at all).
MAX_STIMULATION_S_LIMIT = 10800.0

Emit = Callable[..., None]


def default_slew_per_s(device_max: float) -> float:
    """The gate's default limit on rises for a device whose range is ``[0, device_max]``."""
    return device_max / DEFAULT_FULL_RANGE_RISE_S


@dataclass(frozen=True, slots=True)
class GateOutput:
    """What the gate did on one tick: the value written, the ceiling in force and the flag bits."""

    written: float
    ceiling: float
    flags: int


class SafetyGate:
    """Ceiling, slew limit, ramp-down, e-stop and fault latches, dose limit, keep-alive; see module doc.

    ``emit(kind, reason, **fields)`` receives every clamp, fault and state change.
    """

    def __init__(self, stimulator: Stimulator, period_s: float, emit: Emit, *,
                 slew_per_s: float | None = None, ramp_down_s: float = DEFAULT_RAMP_DOWN_S,
                 max_stimulation_s: float = DEFAULT_MAX_STIMULATION_S) -> None:
        low, high = (float(x) for x in stimulator.intensity_range)
        if not (math.isfinite(high) and high > 0 and low == 0):
            raise ValueError("stimulator intensity_range must be (0, maximum > 0), "
                             f"not {stimulator.intensity_range}")
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a positive number of seconds, not {period_s}")
        if slew_per_s is None:
            slew_per_s = default_slew_per_s(high)
        if not (math.isfinite(slew_per_s) and slew_per_s > 0):
            raise ValueError(f"slew_per_s must be positive, not {slew_per_s}")
        if not (math.isfinite(ramp_down_s) and 0 < ramp_down_s <= 5):
            raise ValueError(f"ramp_down_s must be in (0, 5] s, not {ramp_down_s}")
        self.stimulator = stimulator
        self.period_s = float(period_s)
        self.device_max = high
        self.unit = stimulator.unit
        self.slew_per_s = float(slew_per_s)
        self.slew_step = self.slew_per_s * self.period_s
        self.ramp_down_s = float(ramp_down_s)
        self._emit = emit
        # Limits (set by the session and the clinician).
        self.tolerated_max: float | None = None
        self.test_ceiling: float | None = None
        self.clinician_cap: float | None = None
        self.electrode_area_cm2: float | None = None
        self.force_cap_n: float | None = None
        self.max_stimulation_s = float(max_stimulation_s)
        # State.
        self.stimulation_s = 0.0
        self.last_written = 0.0
        self.estop_source: str | None = None
        self.fault_reason: str | None = None
        self._ramp_level: float | None = None    # a normal stop's present upper bound
        self._ramp_from = 0.0
        self._ramp_n = 0
        self._ramp_ticks = 1
        self.clamp_count = 0          # clamp episodes (consecutive clamped ticks count once)
        self.clamped_ticks = 0
        self._clamping = False
        self._dose_reported = False

    # ----------------------------------------------------------------------------------------- limits
    @property
    def ceiling(self) -> float:
        """The highest intensity the gate lets through now (device units)."""
        return self._ceiling_and_cause()[0]

    def _ceiling_and_cause(self) -> tuple[float, str]:
        candidates = [(self.device_max, "the device's range")]
        if self.test_ceiling is not None:
            candidates.append((self.test_ceiling, "the max-voltage test's ceiling"))
        elif self.tolerated_max is not None:
            candidates.append((self.tolerated_max, "the participant's tolerated maximum"))
        else:
            candidates.append((0.0, "no tolerated maximum yet (run the max-voltage test)"))
        if self.clinician_cap is not None:
            candidates.append((self.clinician_cap, "the clinician's cap"))
        if self.electrode_area_cm2 is not None and self.unit == "mA":
            candidates.append((MAX_CURRENT_DENSITY_MA_PER_CM2 * self.electrode_area_cm2,
                               "the charge-density limit of 2 mA/cm^2"))
        value, cause = min(candidates, key=lambda c: c[0])
        return max(0.0, value), cause

    @property
    def dose_exhausted(self) -> bool:
        return self.stimulation_s >= self.max_stimulation_s

    @property
    def latched(self) -> bool:
        return self.estop_source is not None or self.fault_reason is not None

    @property
    def ramping_down(self) -> bool:
        return self._ramp_level is not None

    # ------------------------------------------------------------------------------- stops and latches
    def estop(self, source: str, t_s: float) -> None:
        """Emergency stop: zero now (``Stimulator.stop``), zero on every tick until ``release``."""
        first = self.estop_source is None
        if first:
            self.estop_source = source or "unknown"
        self._zero_now(t_s)
        if first:
            self._emit(ev.ESTOP, f"Emergency stop ({self.estop_source}).", t_s=t_s, source=self.estop_source)

    def fault(self, reason: str, t_s: float) -> None:
        """A fault: zero now, latched until ``release``. The first reason is kept (it is the cause)."""
        first = self.fault_reason is None
        if first:
            self.fault_reason = reason
        self._zero_now(t_s)
        if first:
            self._emit(ev.FAULT, reason, t_s=t_s)

    def release(self, user: str, t_s: float) -> bool:
        """Clear the e-stop and fault latches (an explicit act of a clinician). Returns whether anything
        was latched. Stimulation does not restart by itself: a procedure has to be started again."""
        if not self.latched:
            return False
        was = {"estop": self.estop_source, "fault": self.fault_reason}
        self.estop_source = None
        self.fault_reason = None
        self._ramp_level = None
        self._emit(ev.RELEASE, f"Released by {user}.", t_s=t_s, user=user, cleared=was)
        return True

    def begin_stop(self, reason: str, t_s: float) -> None:
        """A normal stop: ramp from the present output to zero within ``ramp_down_s``."""
        if self.last_written <= 0 or self._ramp_level is not None:
            return
        self._ramp_level = self._ramp_from = self.last_written
        self._ramp_n = 0
        self._ramp_ticks = max(1, math.ceil(self.ramp_down_s / self.period_s - 1e-9))
        self._emit(ev.STOP, reason, t_s=t_s, from_intensity=self.last_written)

    def _zero_now(self, t_s: float) -> None:
        self._ramp_level = None
        self.last_written = 0.0
        try:
            self.stimulator.stop()
        except Exception as exc:  # the latch holds anyway; the next tick writes zero again
            self._emit(ev.FAULT, f"The stimulator did not accept the stop: {exc}", t_s=t_s)

    # ------------------------------------------------------------------------------------ every tick
    def apply(self, command: float | None, t_s: float) -> GateOutput:
        """Decide this tick's output from ``command`` (None: nothing asked), write it, feed keep-alive."""
        flags = 0
        ceiling, cause = self._ceiling_and_cause()
        if command is not None and not _is_finite(command):
            self.fault(f"The controller produced an invalid command ({command!r}).", t_s)
        if self.latched:
            out = 0.0
            flags |= ev.FLAG_ESTOP if self.estop_source is not None else 0
            flags |= ev.FLAG_FAULT if self.fault_reason is not None else 0
            self._clamping = False
        else:
            target = 0.0 if command is None else float(command)
            if target < 0:
                target = 0.0
                flags |= ev.FLAG_NEGATIVE
            if self.dose_exhausted:
                command = None
                target = 0.0
                if not self._dose_reported:
                    self._dose_reported = True
                    self.begin_stop(f"The session's maximum stimulation time of {self.max_stimulation_s:g} s "
                                    "has been reached.", t_s)
            if self._ramp_level is not None:
                # The ramp is an upper bound that falls linearly; with nothing asked it is the output.
                self._ramp_n += 1
                self._ramp_level = self._ramp_from * max(0.0, 1.0 - self._ramp_n / self._ramp_ticks)
                target = self._ramp_level if command is None else min(target, self._ramp_level)
                target = min(target, self.last_written)   # a stop never rises (e.g. after a cap is lifted)
                flags |= ev.FLAG_RAMP_DOWN
                if self._ramp_level <= 0.0:
                    self._ramp_level = None
            if target > ceiling:
                flags |= ev.FLAG_CLAMPED
                self.clamped_ticks += 1
                if not self._clamping:
                    self.clamp_count += 1
                    self._emit(ev.CLAMP, f"The command {target:.3g} {self.unit} was cut to {ceiling:.3g} "
                                         f"{self.unit} ({cause}).", t_s=t_s, command=target, ceiling=ceiling,
                               cause=cause, count=self.clamp_count)
                target = ceiling
            self._clamping = bool(flags & ev.FLAG_CLAMPED)
            if target > self.last_written + self.slew_step:
                target = self.last_written + self.slew_step
                flags |= ev.FLAG_SLEW
            out = target
        try:
            self.stimulator.write(out)
            self.stimulator.keep_alive()
        except Exception as exc:
            self.fault(f"The stimulator failed: {exc}", t_s)
            out = 0.0
            flags |= ev.FLAG_FAULT
        self.last_written = out
        if out > 0:
            self.stimulation_s += self.period_s
        return GateOutput(out, ceiling, flags)

    def limits(self) -> dict:
        ceiling, cause = self._ceiling_and_cause()
        return {"ceiling": ceiling, "ceiling_cause": cause, "device_max": self.device_max, "unit": self.unit,
                "tolerated_max": self.tolerated_max, "test_ceiling": self.test_ceiling,
                "clinician_cap": self.clinician_cap, "force_cap_n": self.force_cap_n,
                "electrode_area_cm2": self.electrode_area_cm2, "max_stimulation_s": self.max_stimulation_s,
                "stimulation_s": round(self.stimulation_s, 6), "slew_per_s": self.slew_per_s,
                "ramp_down_s": self.ramp_down_s, "clamp_count": self.clamp_count,
                "clamped_ticks": self.clamped_ticks}


def _is_finite(x: object) -> bool:
    try:
        return math.isfinite(x)  # type: ignore[arg-type]
    except TypeError:
        return False
