"""The virtual participant as devices: a stimulator, a force sensor and a participant button over one
``science.participant.SimulatedParticipant``, advancing with the station's shared ``Clock``.

Time: the simulated participant is stepped in whole periods of ``period_s``. Whenever the station touches a
device (``read_latest``, ``write``, ``keep_alive``, ``stop``), the plant first catches up to the clock's now
with the intensity that was in force, so the intensity written at one tick is held (zero-order hold) until
the next write: with a ``ManualClock`` advanced by one period per tick, the loop runs as fast as the CPU
allows; with ``MonotonicClock`` it runs in real time.

Keep-alive: like ScienceMode2's 1200 ms watchdog (DESIGN.md section 3), a stimulating stimulator that
receives no ``keep_alive()`` for longer than ``watchdog_s`` of clock time sets its intensity to zero by
itself and reports it once through ``poll_error()``. It stays at zero, ignoring writes, until the next
``keep_alive()``; then only a new ``write()`` starts it again. The watchdog runs while stimulating: a write
that starts stimulation from zero arms it, so an idle station need not feed it.
"""

from __future__ import annotations

import math

from fesdash.devices.base import DeviceError, ForceSample
from fesdash.devices.clock import Clock
from fesdash.science.participant import ParticipantReading, ParticipantSpec, SimulatedParticipant

#: catching up more than this many periods at zero intensity only simulates the last of them: after so
#: long at rest the force has decayed, so an idle hour with a real clock does not cost seconds of CPU.
_MAX_IDLE_CATCH_UP = 100_000


class VirtualParticipant:
    """``.stimulator`` (kind "virtual", unit "%", range 0..100), ``.sensor`` (sample period ``period_s``)
    and ``.button`` over one simulated participant."""

    def __init__(self, spec: ParticipantSpec, clock: Clock, period_s: float, seed: int | None = None,
                 watchdog_s: float = 1.2, substeps: int = 1) -> None:
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: must be a positive number, got {period_s!r}")
        if not (isinstance(watchdog_s, (int, float)) and watchdog_s > 0):
            raise ValueError(f"watchdog_s: must be a positive number, got {watchdog_s!r}")
        self.spec = spec
        self.clock = clock
        self.period_s = float(period_s)
        self.watchdog_s = float(watchdog_s)
        self.participant = SimulatedParticipant(spec, self.period_s, seed=seed, substeps=substeps)
        self._t0 = clock.now()
        self._steps = 0
        self._intensity = 0.0
        self._last_keep_alive = self._t0
        self._watchdog_tripped = False
        self._pending_error: str | None = None
        self._last_reading: ParticipantReading | None = None
        self._last_read_step = 0
        self._stop_pressed = False
        self.stimulator = VirtualStimulator(self)
        self.sensor = VirtualForceSensor(self)
        self.button = VirtualButton(self)

    # --- the shared state ------------------------------------------------------------------------------
    @property
    def intensity(self) -> float:
        """The intensity the virtual muscle receives now (after any watchdog stop)."""
        return self._intensity

    @property
    def last_reading(self) -> ParticipantReading | None:
        """The simulated participant's last reading (true force, fatigue gain, ...), for tests and UI."""
        return self._last_reading

    @property
    def t_s(self) -> float:
        """Clock time of the last simulated period's end."""
        return self._t0 + self._steps * self.period_s

    def catch_up(self) -> None:
        """Step the participant over every whole period that has elapsed on the clock."""
        target = int(math.floor((self.clock.now() - self._t0) / self.period_s + 1e-9))
        n = target - self._steps
        if n <= 0:
            return
        h = self.period_s
        if self._intensity == 0.0 and n > _MAX_IDLE_CATCH_UP:
            self._steps = target - _MAX_IDLE_CATCH_UP
            n = _MAX_IDLE_CATCH_UP
        step = self.participant.step
        deadline = self._last_keep_alive + self.watchdog_s
        reading = self._last_reading
        for _ in range(n):
            if self._intensity != 0.0 and self._t0 + self._steps * h > deadline + 1e-9:
                self._trip_watchdog()
            reading = step(self._intensity)
            self._steps += 1
        self._last_reading = reading

    def _trip_watchdog(self) -> None:
        self._intensity = 0.0
        if not self._watchdog_tripped:
            self._watchdog_tripped = True
            self._pending_error = (f"virtual stimulator: no keep-alive for more than {self.watchdog_s:g} s, "
                                   "stimulation stopped by its watchdog")

    def press_stop(self) -> None:
        """The participant presses the stop button (once; read by ``button.stop_requested``)."""
        self._stop_pressed = True


class VirtualStimulator:
    kind = "virtual"
    is_virtual = True
    unit = "%"
    intensity_range = (0.0, 100.0)

    def __init__(self, owner: VirtualParticipant) -> None:
        self._p = owner
        self._open = False

    def open(self) -> None:
        self._p.catch_up()
        self._open = True
        self._p._last_keep_alive = self._p.clock.now()

    def write(self, intensity: float) -> None:
        if not self._open:
            raise DeviceError("virtual stimulator: not open")
        x = float(intensity)
        lo, hi = self.intensity_range
        if not (math.isfinite(x) and lo <= x <= hi):
            raise DeviceError(f"virtual stimulator: intensity {intensity!r} outside {lo:g}..{hi:g} "
                              f"{self.unit}")
        p = self._p
        p.catch_up()
        if p._watchdog_tripped:
            return  # latched at zero until the next keep_alive()
        if x > 0.0 and p._intensity == 0.0:
            # stimulation starts: the watchdog is armed from now (an idle station need not feed it)
            p._last_keep_alive = p.clock.now()
        p._intensity = x

    def keep_alive(self) -> None:
        p = self._p
        p.catch_up()
        p._last_keep_alive = p.clock.now()
        p._watchdog_tripped = False

    def stop(self) -> None:
        p = self._p
        p.catch_up()
        p._intensity = 0.0

    def poll_error(self) -> str | None:
        p = self._p
        p.catch_up()
        err, p._pending_error = p._pending_error, None
        return err

    def close(self) -> None:
        self.stop()
        self._open = False


class VirtualForceSensor:
    kind = "virtual"
    is_virtual = True

    def __init__(self, owner: VirtualParticipant) -> None:
        self._p = owner
        self.sample_period_s = owner.period_s
        self._offset = (0.0, 0.0, 0.0, 0.0)

    def open(self) -> None:
        self._p.catch_up()

    def read_latest(self) -> ForceSample | None:
        """The newest sample, or None if no period has ended since the last call."""
        p = self._p
        p.catch_up()
        if p._steps == p._last_read_step or p._last_reading is None:
            return None
        p._last_read_step = p._steps
        r = p._last_reading
        o = self._offset
        return ForceSample(p.t_s, r.force_n - o[0], r.force_x_n - o[1], r.force_y_n - o[2],
                           r.force_z_n - o[3])

    def tare(self) -> None:
        """Zero at the present reading (taken at rest: the measured noise sample becomes the offset)."""
        p = self._p
        p.catch_up()
        r = p._last_reading
        if r is None:
            self._offset = (0.0, 0.0, 0.0, 0.0)
        else:
            self._offset = (r.force_n, r.force_x_n, r.force_y_n, r.force_z_n)

    def poll_error(self) -> str | None:
        return None

    def close(self) -> None:
        pass


class VirtualButton:
    """The participant asks to stop: while the intensity is above the tolerated maximum (as a person would
    in the max-voltage test), or once after ``press_stop()``."""

    def __init__(self, owner: VirtualParticipant) -> None:
        self._p = owner

    def stop_requested(self) -> bool:
        p = self._p
        p.catch_up()
        pressed, p._stop_pressed = p._stop_pressed, False
        above = p._intensity > p.spec.tolerated_max or (
            p._last_reading is not None and p._last_reading.wants_to_stop)
        return pressed or above
