"""The line-protocol stimulator, for self-built stimulators such as the paper's PWM one
(``docs/hardware.md`` is the firmware writer's specification).

Host to firmware::

    P <seq> <intensity> <lease_ms>    output <intensity> (firmware units, e.g. % duty) for at most
                                      <lease_ms> from receipt; then zero, by itself, unless a new P came
    X <seq>                           zero now
    I?                                send your I line

Firmware to host::

    A <seq> <applied>                 acknowledgement of P or X with the intensity now applied
    I <key>=<value> ...               information, e.g. "I kind=stimulator version=1 unit=% max=100"
    E <text>                          an error (over-current, open electrode, ...): a fault here

**The lease is the keep-alive.** Every P carries one, and the firmware must stop when it runs out: a host
that hangs, crashes or loses its cable stops a self-built stimulator within one lease (DESIGN.md s. 3).
The host repeats P from the control tick only (``write`` when the value changes, ``keep_alive`` at least
every ``lease_ms / 4``), never from a thread of its own.

Faults: an acknowledgement later than ``ack_timeout_s`` or out of order, an applied intensity above what
was commanded, garbage, a firmware error, a lost port.
"""

from __future__ import annotations

import contextlib
import math
from collections import deque

import serial

from fesdash.devices.base import DeviceError
from fesdash.devices.clock import Clock, MonotonicClock
from fesdash.devices.line_protocol.lines import (
    DEFAULT_BAUDRATE,
    LineError,
    LineSplitter,
    PartialLine,
    fmt,
    integer,
    key_values,
    number,
)
from fesdash.devices.serial_port import close_port, open_serial, read_available, write_all

NAME = "line stimulator"
_SEQ_MOD = 2**32


class LineStimulator:
    kind = "line"
    is_virtual = False

    def __init__(self, port_url: str, clock: Clock | None = None, *, unit: str = "%", maximum: float = 100.0,
                 lease_ms: int = 200, ack_timeout_s: float = 0.1, baudrate: int = DEFAULT_BAUDRATE) -> None:
        if not (math.isfinite(maximum) and maximum > 0):
            raise ValueError(f"maximum must be a positive intensity, not {maximum}")
        if not 20 <= lease_ms <= 2000:
            raise ValueError(f"lease_ms must be 20..2000 ms, not {lease_ms}")
        if not 0 < ack_timeout_s < lease_ms / 1000:
            raise ValueError(f"ack_timeout_s must be positive and shorter than the lease, "
                             f"not {ack_timeout_s}")
        self.port_url = port_url
        self.unit = unit
        self.intensity_range = (0.0, float(maximum))
        self.lease_ms = int(lease_ms)
        self.ack_timeout_s = ack_timeout_s
        self.baudrate = baudrate
        self._refresh_s = lease_ms / 1000 / 4
        self._clock = clock or MonotonicClock()
        self._port: serial.SerialBase | None = None
        self._reset()

    def _reset(self) -> None:
        self._splitter = LineSplitter()
        self._seq = 0
        self._in_flight: deque[tuple[int, float, float]] = deque()   # (seq, sent_at, intensity)
        self._desired = 0.0
        self._sent_value: float | None = None
        self._last_sent_at = -math.inf
        self._applied = 0.0
        self._error: str | None = None
        self.info: dict[str, str] = {}

    @property
    def applied_intensity(self) -> float:
        return self._applied

    # --- Stimulator ----------------------------------------------------------------------------------

    def open(self) -> None:
        self.close()
        self._reset()
        self._port = open_serial(self.port_url, baudrate=self.baudrate, what=NAME)
        with contextlib.suppress(serial.SerialException, OSError):
            self._port.reset_input_buffer()
        self._write_line("I?")
        self._send_stop()

    def write(self, intensity: float) -> None:
        if not math.isfinite(intensity):
            self._fail(f"{NAME}: the intensity to send was not a number ({intensity}); stimulation stopped")
            self._desired = 0.0
            self._send_stop()
            return
        low, high = self.intensity_range
        self._desired = round(min(max(float(intensity), low), high), 3)
        self._service()
        if self._error is None and self._desired != self._sent_value:
            self._send_power(self._desired)

    def keep_alive(self) -> None:
        self._service()
        if self._error is None and self._desired > 0 and \
                self._clock.now() - self._last_sent_at >= self._refresh_s - 1e-9:
            self._send_power(self._desired)

    def stop(self) -> None:
        self._desired = 0.0
        self._send_stop()

    def poll_error(self) -> str | None:
        self._service()
        return self._error

    def close(self) -> None:
        port = self._port
        if port is None:
            return
        self._send_stop()
        self._port = None
        close_port(port)  # no flush (tcdrain): it could wait for ever on firmware that stopped reading

    # --- the machinery ----------------------------------------------------------------------------------

    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = (self._seq + 1) % _SEQ_MOD
        return seq

    def _write_line(self, text: str) -> bool:
        if self._port is None:
            return False
        try:
            write_all(self._port, (text + "\n").encode("ascii"), NAME)
            return True
        except DeviceError as exc:
            self._fail(str(exc))
            return False

    def _send_power(self, intensity: float) -> None:
        seq = self._next_seq()
        if self._write_line(f"P {seq} {fmt(intensity)} {self.lease_ms}"):
            now = self._clock.now()
            self._in_flight.append((seq, now, intensity))
            self._sent_value = intensity
            self._last_sent_at = now

    def _send_stop(self) -> None:
        seq = self._next_seq()
        if self._write_line(f"X {seq}"):
            self._in_flight.append((seq, self._clock.now(), 0.0))
            self._sent_value = 0.0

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
            close_port(self._port)
            self._port = None
            return
        for line in self._splitter.feed(data) if data else ():
            if isinstance(line, LineError):
                self._fail(f"{NAME}: garbage on the line ({line})")
                continue
            try:
                self._handle(line)
            except LineError as exc:
                if not isinstance(line, PartialLine):
                    self._fail(f"{NAME}: garbage on the line ({exc})")
        if self._in_flight and self._clock.now() - self._in_flight[0][1] > self.ack_timeout_s + 1e-9:
            seq = self._in_flight[0][0]
            self._fail(f"{NAME}: no acknowledgement of command {seq} within {self.ack_timeout_s * 1000:.0f} "
                       "ms; stimulation stopped")
            self._in_flight.clear()
        if self._error is not None and self._sent_value not in (None, 0.0):
            self._send_stop()  # once: from now on the sent value is 0

    def _handle(self, line: str) -> None:
        fields = line.split(" ")
        kind = fields[0]
        if kind == "A":
            if len(fields) != 3:
                raise LineError(f"an acknowledgement has 3 fields (A seq applied): {line!r}")
            seq = integer(fields[1], "seq", line)
            applied = number(fields[2], "applied", line)
            if not self._in_flight:
                raise LineError(f"acknowledgement {seq} for nothing sent")
            expected_seq, _, commanded = self._in_flight.popleft()
            if seq != expected_seq:
                self._fail(f"{NAME}: acknowledgement {seq} where {expected_seq} was due (out of step)")
                return
            if applied > commanded + 1e-6:
                self._fail(f"{NAME}: the firmware applies {applied:g} {self.unit} where {commanded:g} was "
                           "commanded; stimulation stopped")
                return
            self._applied = applied
        elif kind == "I":
            self.info.update(key_values(fields[1:], line))
        elif kind == "E":
            self._fail(f"{NAME} reports an error: {line[2:] or '(no text)'}")
        else:
            raise LineError(f"unknown line {line!r}")
