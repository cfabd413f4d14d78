"""The line-protocol force sensor: a load cell or a multi-axis sensor behind a microcontroller that streams
one ASCII line per sample (``docs/hardware.md`` is the firmware writer's specification).

Firmware to host::

    S <seq> <t_us> <fx> <fy> <fz>     one sample: counter, firmware clock in us, three components
    B <0|1>                           the participant's stop button released / pressed (optional)
    I <key>=<value> ...               information, e.g. "I kind=sensor version=1 rate_hz=100 axes=3"
    E <text>                          the firmware reports an error (a fault here)

Host to firmware: ``I?`` (send your I line). The host does the rest: per-axis scale calibration and tare,
the resultant sqrt(fx^2 + fy^2 + fz^2) (or one signed axis), timestamps mapped to the station clock,
a check of the sample rate and a drift check at rest. Garbage, a firmware error or a wrong sample rate is
reported by ``poll_error`` and stops stimulation (DESIGN.md s. 3).
"""

from __future__ import annotations

import contextlib
import math
from collections import deque
from dataclasses import dataclass

import serial

from fesdash.devices.base import DeviceError, ForceSample
from fesdash.devices.clock import Clock, MonotonicClock
from fesdash.devices.line_protocol.lines import (
    DEFAULT_BAUDRATE,
    LineError,
    LineSplitter,
    PartialLine,
    integer,
    key_values,
    number,
)
from fesdash.devices.serial_port import close_port, open_serial, read_available, write_all

NAME = "force sensor"
AXES = ("x", "y", "z")
RESULTANTS = ("magnitude", *AXES)
_WRAP_US = 2**32


@dataclass(frozen=True, slots=True)
class RateReport:
    expected_hz: float
    measured_hz: float
    samples: int
    lost: int
    ok: bool

    @property
    def message(self) -> str:
        return (f"force sensor streams at {self.measured_hz:.1f} Hz ({self.samples} samples, "
                f"{self.lost} lost); configured {self.expected_hz:.1f} Hz")


@dataclass(frozen=True, slots=True)
class DriftReport:
    duration_s: float
    drift_n_per_s: float
    mean_n: float
    std_n: float
    limit_n_per_s: float
    ok: bool

    @property
    def message(self) -> str:
        verdict = "within" if self.ok else "OUTSIDE"
        return (f"at rest over {self.duration_s:.1f} s: drift {self.drift_n_per_s:+.4f} N/s ({verdict} "
                f"+-{self.limit_n_per_s} N/s), mean {self.mean_n:.3f} N, noise std {self.std_n:.3f} N")


#: How fast the sensor's clock may run slow against the station's and still be followed (1000 ppm: a
#: microcontroller crystal is within +-100 ppm; a clock further off fails the sample-rate check long before).
MAX_CLOCK_DRIFT = 1e-3


class StationTime:
    """The sensor's clock (``t_us``) on the station's clock: ``t = t_dev + offset``.

    The offset is the smallest ``arrival - t_dev`` seen, so that a sample is never dated after it arrived
    and the way to the host (USB transfers, the kernel's tty work, a tick that reads late) does not move its
    date. A sensor clock that runs slow makes every ``arrival - t_dev`` grow, and the smallest one would
    stay behind for ever (its samples would look older and older: a spurious "stale" after some minutes);
    the offset may therefore also rise, by at most ``MAX_CLOCK_DRIFT`` of the sensor's elapsed time, which a
    burst of late deliveries cannot do much with (1 ms per second of burst).
    """

    def __init__(self, max_drift: float = MAX_CLOCK_DRIFT) -> None:
        self.max_drift = float(max_drift)
        self.offset_s: float | None = None
        self._last_dev_s: float | None = None

    def reset(self) -> None:
        self.offset_s = None
        self._last_dev_s = None

    def date(self, t_dev_s: float, arrival_s: float) -> float:
        """The station time at which the sample with device time ``t_dev_s`` (arrived at ``arrival_s``) was
        taken; never after ``arrival_s``."""
        candidate = arrival_s - t_dev_s
        if self.offset_s is None or self._last_dev_s is None:
            self.offset_s = candidate
        else:
            allowed = self.offset_s + self.max_drift * max(0.0, t_dev_s - self._last_dev_s)
            self.offset_s = min(candidate, allowed)
        self._last_dev_s = t_dev_s
        return t_dev_s + self.offset_s


class LineParticipantButton:
    """The participant's stop button wired to the sensor's microcontroller (``B`` lines)."""

    def __init__(self, sensor: LineForceSensor) -> None:
        self._sensor = sensor

    def stop_requested(self) -> bool:
        self._sensor._service()
        pressed, self._sensor._button_edge = self._sensor._button_edge, False
        return pressed or self._sensor._button_down


class LineForceSensor:
    kind = "line"
    is_virtual = False

    def __init__(self, port_url: str, clock: Clock | None = None, *, sample_period_s: float = 0.01,
                 baudrate: int = DEFAULT_BAUDRATE, scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
                 resultant: str = "magnitude", rate_tolerance: float = 0.2, history_s: float = 10.0,
                 range_n: float | None = None) -> None:
        if not (math.isfinite(sample_period_s) and sample_period_s > 0):
            raise ValueError(f"sample_period_s must be a positive number, not {sample_period_s}")
        if resultant not in RESULTANTS:
            raise ValueError(f"resultant must be one of {', '.join(RESULTANTS)}, not {resultant!r}")
        if len(scale) != 3 or not all(math.isfinite(s) and s != 0 for s in scale):
            raise ValueError(f"scale must be three finite non-zero factors, not {scale}")
        if range_n is not None and not (math.isfinite(range_n) and range_n > 0):
            raise ValueError(f"range_n must be a positive force, not {range_n}")
        self.port_url = port_url
        #: the sensor's measuring range (|force| in N); the runtime treats a reading beyond it as a fault
        self.range_n = range_n
        self.sample_period_s = float(sample_period_s)
        self.baudrate = baudrate
        self.resultant = resultant
        self.rate_tolerance = rate_tolerance
        self._clock = clock or MonotonicClock()
        self._scale = [float(s) for s in scale]
        self._zero_raw = [0.0, 0.0, 0.0]
        self._history: deque[tuple[float, float, float, float]] = deque(
            maxlen=max(50, int(history_s / self.sample_period_s)))
        self._port: serial.SerialBase | None = None
        self.button = LineParticipantButton(self)
        self._reset()

    def _reset(self) -> None:
        self._splitter = LineSplitter()
        self._latest: ForceSample | None = None
        self._unread = False
        self._error: str | None = None
        self._time = StationTime()
        self._last_seq: int | None = None
        self._last_t_us: int | None = None
        self._unwrap_us = 0
        self._lost = 0
        self._history.clear()
        self._last_arrival: float | None = None
        self._rate_checked_at = -math.inf
        self._button_down = False
        self._button_edge = False
        self.info: dict[str, str] = {}

    # --- ForceSensor ------------------------------------------------------------------------------------

    def open(self) -> None:
        self.close()
        self._reset()
        self._port = open_serial(self.port_url, baudrate=self.baudrate, what=NAME)
        with contextlib.suppress(serial.SerialException, OSError):
            self._port.reset_input_buffer()
        self._opened_at = self._clock.now()
        self._send(b"I?\n")

    def read_latest(self) -> ForceSample | None:
        self._service()
        if not self._unread:
            return None
        self._unread = False
        return self._latest

    def tare(self) -> None:
        """Zero each axis at the mean of the last 0.1 s of raw readings (the participant at rest)."""
        self._service()
        recent = self._recent(0.1)
        if not recent:
            raise DeviceError("force sensor: no sample yet to tare on; is the sensor streaming?")
        self._zero_raw = [sum(r[i + 1] for r in recent) / len(recent) for i in range(3)]

    def poll_error(self) -> str | None:
        self._service()
        if self._error is not None:
            return self._error
        latest = self._latest
        if latest is not None:
            # judged on when the newest sample was taken (its own timestamp, never after it arrived): the age
            # of what the station knows, not the time since a tick last found bytes. The runtime's input
            # monitor judges the same age against a bound no longer than this one and stops first.
            age_s = self._clock.now() - latest.t_s
            if age_s > max(5 * self.sample_period_s, 0.05):
                return f"force sensor: no sample for {age_s * 1000:.0f} ms (the line went quiet)"
        return None

    def close(self) -> None:
        port, self._port = self._port, None
        close_port(port)

    # --- calibration and checks ---------------------------------------------------------------------------

    @property
    def scale(self) -> tuple[float, float, float]:
        return tuple(self._scale)  # type: ignore[return-value]

    def calibrate_scale(self, axis: str, known_force_n: float, window_s: float = 0.5) -> float:
        """With a known force (a calibration weight) on ``axis`` after a tare at rest, set that axis's
        scale so the mean of the last ``window_s`` reads ``known_force_n``; returns the new scale."""
        if axis not in AXES:
            raise ValueError(f"axis must be one of x, y, z, not {axis!r}")
        if not (math.isfinite(known_force_n) and known_force_n != 0):
            raise ValueError(f"known_force_n must be a non-zero force, not {known_force_n}")
        self._service()
        recent = self._recent(window_s)
        if not recent:
            raise DeviceError("force sensor: no samples to calibrate on")
        i = AXES.index(axis)
        mean_raw = sum(r[i + 1] for r in recent) / len(recent)
        span = mean_raw - self._zero_raw[i]
        if abs(span) < 1e-9:
            raise DeviceError(f"force sensor: axis {axis} does not respond to the calibration force "
                              "(reading equals the tare); is the force on that axis?")
        self._scale[i] = known_force_n / span
        return self._scale[i]

    def sample_rate_check(self, window_s: float = 1.0) -> RateReport:
        """The sample rate from the firmware's timestamps over the last ``window_s``."""
        self._service()
        return self._rate_report(window_s)

    def _rate_report(self, window_s: float) -> RateReport:
        recent = self._recent(window_s)
        expected = 1.0 / self.sample_period_s
        if len(recent) < 3:
            return RateReport(expected, 0.0, len(recent), self._lost, False)
        span = recent[-1][0] - recent[0][0]
        measured = (len(recent) - 1) / span if span > 0 else math.inf
        ok = abs(measured / expected - 1.0) <= self.rate_tolerance
        return RateReport(expected, measured, len(recent), self._lost, ok)

    def drift_check(self, duration_s: float = 5.0, limit_n_per_s: float = 0.05) -> DriftReport:
        """Least-squares slope of the resultant over the last ``duration_s`` (the participant at rest)."""
        self._service()
        recent = self._recent(duration_s)
        if len(recent) < 10:
            raise DeviceError(f"force sensor: {len(recent)} samples in the last {duration_s} s, too few "
                              "for a drift check")
        ts = [r[0] for r in recent]
        fs = [self._resultant(*self._calibrated(r[1:])) for r in recent]
        n = len(ts)
        t_mean = sum(ts) / n
        f_mean = sum(fs) / n
        sxx = sum((t - t_mean) ** 2 for t in ts)
        slope = sum((t - t_mean) * (f - f_mean) for t, f in zip(ts, fs, strict=True)) / sxx if sxx else 0.0
        std = math.sqrt(sum((f - f_mean) ** 2 for f in fs) / max(1, n - 1))
        return DriftReport(ts[-1] - ts[0], slope, f_mean, std, limit_n_per_s, abs(slope) <= limit_n_per_s)

    # --- the machinery ----------------------------------------------------------------------------------

    def _recent(self, window_s: float) -> list[tuple[float, float, float, float]]:
        if not self._history:
            return []
        oldest = self._history[-1][0] - window_s - 1e-9
        out = []
        for r in reversed(self._history):  # newest first; stop at the window's start
            if r[0] < oldest:
                break
            out.append(r)
        out.reverse()
        return out

    def _calibrated(self, raw: tuple[float, float, float] | list[float]) -> tuple[float, float, float]:
        s, z = self._scale, self._zero_raw
        return (s[0] * (raw[0] - z[0]), s[1] * (raw[1] - z[1]), s[2] * (raw[2] - z[2]))

    def _resultant(self, fx: float, fy: float, fz: float) -> float:
        if self.resultant == "magnitude":
            return math.sqrt(fx * fx + fy * fy + fz * fz)
        return (fx, fy, fz)[AXES.index(self.resultant)]

    def _send(self, data: bytes) -> None:
        if self._port is None:
            return
        try:
            write_all(self._port, data, NAME)
        except DeviceError as exc:
            self._fail(str(exc))

    def _fail(self, reason: str) -> None:
        if self._error is None:
            self._error = reason

    def _service(self) -> None:
        if self._port is None:
            return
        try:
            data = read_available(self._port, NAME)
        except DeviceError as exc:
            self._fail(str(exc))
            self.close()
            return
        if not data:
            return
        now = self._clock.now()
        for line in self._splitter.feed(data):
            if isinstance(line, LineError):
                self._fail(f"force sensor: garbage on the line ({line})")
                continue
            try:
                self._handle(line, now)
            except LineError as exc:
                if not isinstance(line, PartialLine):
                    self._fail(f"force sensor: garbage on the line ({exc})")
        self._check_rate()

    def _handle(self, line: str, now: float) -> None:
        fields = line.split(" ")
        kind = fields[0]
        if kind == "S":
            if len(fields) != 6:
                raise LineError(f"a sample has 6 fields (S seq t_us fx fy fz), not {len(fields)}: {line!r}")
            seq = integer(fields[1], "seq", line)
            t_us = integer(fields[2], "t_us", line)
            raw = (number(fields[3], "fx", line), number(fields[4], "fy", line),
                   number(fields[5], "fz", line))
            self._on_sample(seq, t_us, raw, now)
        elif kind == "B" and len(fields) == 2 and fields[1] in ("0", "1"):
            down = fields[1] == "1"
            self._button_edge = self._button_edge or (down and not self._button_down)
            self._button_down = down
        elif kind == "I":
            self.info.update(key_values(fields[1:], line))
            declared = self.info.get("rate_hz")
            if declared is not None:
                rate = number(declared, "rate_hz", line)
                expected = 1.0 / self.sample_period_s
                if abs(rate / expected - 1.0) > 0.01:
                    self._fail(f"force sensor: firmware streams at {rate:g} Hz, the station is configured "
                               f"for {expected:g} Hz")
        elif kind == "E":
            self._fail(f"force sensor reports an error: {line[2:] or '(no text)'}")
        else:
            raise LineError(f"unknown line {line!r}")

    def _on_sample(self, seq: int, t_us: int, raw: tuple[float, float, float], now: float) -> None:
        if self._last_t_us is not None:
            if t_us < self._last_t_us:
                if self._last_t_us - t_us > _WRAP_US // 2:
                    self._unwrap_us += _WRAP_US
                else:
                    raise LineError(f"timestamp went backwards ({self._last_t_us} -> {t_us} us)")
            if self._last_seq is not None:
                gap = (seq - self._last_seq) % _WRAP_US
                if gap == 0:
                    raise LineError(f"sample {seq} repeated")
                self._lost += gap - 1
        self._last_seq, self._last_t_us = seq, t_us
        t_dev_s = (t_us + self._unwrap_us) / 1e6
        t_s = self._time.date(t_dev_s, now)   # when it was taken, on the station's clock (see StationTime)
        self._history.append((t_dev_s, *raw))
        fx, fy, fz = self._calibrated(raw)
        self._latest = ForceSample(t_s, self._resultant(fx, fy, fz), fx, fy, fz)
        self._unread = True
        self._last_arrival = now

    def _check_rate(self) -> None:
        """After 2 s of streaming, a rate off by more than ``rate_tolerance`` is a fault (checked once per
        0.5 s of firmware time, so that a tick pays for it rarely)."""
        if self._error is not None or len(self._history) < 3:
            return
        newest = self._history[-1][0]
        if newest - self._history[0][0] < 2.0 or newest - self._rate_checked_at < 0.5:
            return
        self._rate_checked_at = newest
        report = self._rate_report(window_s=2.0)
        if not report.ok:
            self._fail(report.message)
