"""Emulated line-protocol firmware (``docs/hardware.md``): a stimulator that keeps its lease and a force
sensor that streams. Like the RehaStim2 emulator they keep time with a ``Clock`` and work in ``service()``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from fesdash.devices.base import ForceSample
from fesdash.devices.clock import Clock
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.line_protocol.lines import LineError, LineSplitter, fmt, integer, number


class LineStimulatorEmulator:
    """Firmware of a self-built stimulator: applies ``P`` for its lease, zero on ``X`` or when the lease
    runs out, acknowledges every command."""

    def __init__(self, terminal: PseudoTerminal, clock: Clock, *, unit: str = "%",
                 maximum: float = 100.0) -> None:
        self.terminal = terminal
        self._clock = clock
        self.unit = unit
        self.maximum = maximum
        self._splitter = LineSplitter(lenient_first=False)
        self.intensity = 0.0
        self._lease_until = -math.inf
        self.lease_expiries = 0
        self.respond = True
        self.received: list[str] = []    # the recent lines (bounded)
        self.lines_received = 0

    def service(self) -> None:
        now = self._clock.now()
        data = self.terminal.read()
        for line in self._splitter.feed(data) if data else ():
            if isinstance(line, LineError):
                self._say(f"E bad line: {line}")
                continue
            self.received.append(line)
            self.lines_received += 1
            if len(self.received) > 2000:
                del self.received[:1000]
            self._handle(line, now)
        if self.intensity > 0 and now > self._lease_until + 1e-9:
            self.intensity = 0.0
            self.lease_expiries += 1

    def _say(self, text: str) -> None:
        if self.respond:
            self.terminal.write((text + "\n").encode("ascii"))

    def _handle(self, line: str, now: float) -> None:
        fields = line.split(" ")
        try:
            if fields[0] == "P" and len(fields) == 4:
                seq = integer(fields[1], "seq", line)
                value = number(fields[2], "intensity", line)
                lease_ms = integer(fields[3], "lease_ms", line)
                self.intensity = min(max(value, 0.0), self.maximum)
                self._lease_until = now + lease_ms / 1000.0
                self._say(f"A {seq} {fmt(self.intensity)}")
            elif fields[0] == "X" and len(fields) == 2:
                seq = integer(fields[1], "seq", line)
                self.intensity = 0.0
                self._say(f"A {seq} 0")
            elif line == "I?":
                self._say(f"I kind=stimulator version=1 unit={self.unit} max={fmt(self.maximum)}")
            else:
                self._say(f"E unknown command: {line[:40]}")
        except LineError as exc:
            self._say(f"E {exc}"[:100])


class LineSensorEmulator:
    """Firmware of a force sensor: one ``S`` line per sample period from ``source`` (a function giving the
    newest :class:`ForceSample` or None), and ``B`` lines for the participant's stop button."""

    def __init__(self, terminal: PseudoTerminal, clock: Clock, source: Callable[[], ForceSample | None], *,
                 sample_period_s: float = 0.01, button: Callable[[], bool] | None = None) -> None:
        self.terminal = terminal
        self._clock = clock
        self._source = source
        self._button = button
        self.sample_period_s = sample_period_s
        self._splitter = LineSplitter(lenient_first=False)
        self._t0 = clock.now()
        self._next_at = self._t0
        self._seq = 0
        self._last = ForceSample(0.0, 0.0, 0.0, 0.0, 0.0)
        self._button_down = False
        # fault injection
        self.streaming = True
        self.nonsense = False
        self.announce = True             # answer I? with the sample rate
        # when the samples really went out (the clock's time of the write, not the sample's own time): a
        # firmware stand-in that is itself late must not be mistaken for a late host (bench loop --load)
        self.writes = 0
        self.longest_gap_s = 0.0
        self.late_gaps = 0               # gaps longer than 1.5 sample periods
        self.late_gap_log: list[tuple[float, float]] = []   # (clock time, gap s) of the recent late gaps
        self._last_write_at: float | None = None

    def service(self) -> None:
        now = self._clock.now()
        data = self.terminal.read()
        for line in self._splitter.feed(data) if data else ():
            if line == "I?" and self.announce:
                self.terminal.write(f"I kind=sensor version=1 rate_hz={fmt(1 / self.sample_period_s)} "
                                    "axes=3 unit=N\n".encode("ascii"))
        emitted = False
        for _ in range(1000):  # bounded catch-up
            if now + 1e-9 < self._next_at:
                break
            self._emit(self._next_at)
            self._next_at += self.sample_period_s
            emitted = True
        else:
            self._next_at = now + self.sample_period_s
        if emitted and self.streaming:
            self.writes += 1
            if self._last_write_at is not None:
                gap = now - self._last_write_at
                self.longest_gap_s = max(self.longest_gap_s, gap)
                if gap > 1.5 * self.sample_period_s:
                    self.late_gaps += 1
                    self.late_gap_log.append((now, gap))
                    if len(self.late_gap_log) > 1000:
                        del self.late_gap_log[:500]
            self._last_write_at = now

    def timing_report(self) -> str:
        """How regularly the samples went out (one line, for the command line and the benchmark)."""
        return (f"sensor writes: {self.writes}, longest gap between writes {self.longest_gap_s * 1e3:.1f} "
                f"ms, gaps over {1.5 * self.sample_period_s * 1e3:.0f} ms: {self.late_gaps}")

    def _emit(self, t_s: float) -> None:
        sample = self._source()
        if sample is not None:
            self._last = sample
        if self._button is not None:
            down = bool(self._button())
            if down != self._button_down:
                self._button_down = down
                self.terminal.write(f"B {int(down)}\n".encode("ascii"))
        if not self.streaming:
            return
        if self.nonsense:
            self.terminal.write(b"S 12 x?y 3.0\n")
            return
        t_us = int(round((t_s - self._t0) * 1e6)) % 2**32
        s = self._last
        self.terminal.write(f"S {self._seq} {t_us} {fmt(s.force_x_n)} {fmt(s.force_y_n)} "
                            f"{fmt(s.force_z_n)}\n".encode("ascii"))
        self._seq = (self._seq + 1) % 2**32
