"""The line-protocol force sensor and stimulator against their emulated firmware over real pseudo-terminals,
on a shared ManualClock (virtual time; bytes cross the pty in real time)."""

from __future__ import annotations

import math

import pytest

from fesdash.devices.base import DeviceError, ForceSample, ForceSensor, ParticipantButton, Stimulator
from fesdash.devices.clock import ManualClock
from fesdash.devices.emulators.line_devices import LineSensorEmulator, LineStimulatorEmulator
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.line_protocol.lines import LineError, LineSplitter, PartialLine, fmt
from fesdash.devices.line_protocol.sensor import LineForceSensor
from fesdash.devices.line_protocol.stimulator import LineStimulator

PERIOD_S = 0.01


# --- the line format (no pty) ----------------------------------------------------------------------------

def test_splitter_marks_the_first_line_and_refuses_nonsense():
    splitter = LineSplitter()
    lines = splitter.feed(b"12 3.4\nS 1 2 3 4 5\r\n# comment\n")
    assert lines == ["12 3.4", "S 1 2 3 4 5"] and isinstance(lines[0], PartialLine)
    assert not isinstance(lines[1], PartialLine)
    out = splitter.feed(b"\x00\xffbinary\n")
    assert len(out) == 1 and isinstance(out[0], LineError)
    out = splitter.feed(b"x" * 200)
    assert len(out) == 1 and "longer than" in str(out[0])


def test_number_format_has_no_exponent():
    assert fmt(1e-7) == "0" and fmt(-0.00001) == "0" and fmt(12.5) == "12.5" and fmt(3.0) == "3"


# --- force sensor ---------------------------------------------------------------------------------------

class SensorRig:
    def __init__(self, **sensor_kw) -> None:
        self.clock = ManualClock(50.0)
        self.pty = PseudoTerminal()
        self.force = [0.0, 0.0, 0.0]
        self.button_down = False
        period = sensor_kw.pop("emulator_period_s", PERIOD_S)
        self.emu = LineSensorEmulator(self.pty, self.clock, self._source, sample_period_s=period,
                                      button=lambda: self.button_down)
        self.sensor = LineForceSensor(self.pty.path, self.clock, sample_period_s=PERIOD_S, **sensor_kw)
        self.sensor.open()

    def _source(self) -> ForceSample:
        return ForceSample(self.clock.now(), 0.0, *self.force)

    def run(self, seconds: float) -> list[ForceSample]:
        samples = []
        for _ in range(int(round(seconds / PERIOD_S))):
            self.clock.advance(PERIOD_S)
            self.emu.service()
            self.pty_settle()
            sample = self.sensor.read_latest()
            if sample is not None:
                samples.append(sample)
        return samples

    def pty_settle(self) -> None:
        port = self.sensor._port
        if port is not None:
            import select
            select.select([port.fileno()], [], [], 0.002)

    def close(self) -> None:
        self.sensor.close()
        self.pty.close()


@pytest.fixture
def srig():
    r = SensorRig()
    yield r
    r.close()


pytestmark = pytest.mark.hardware


def test_sensor_is_a_force_sensor(srig):
    assert isinstance(srig.sensor, ForceSensor) and isinstance(srig.sensor.button, ParticipantButton)
    assert srig.sensor.kind == "line" and not srig.sensor.is_virtual


def test_three_components_resultant_and_timestamps(srig):
    srig.force = [3.0, 4.0, 12.0]
    samples = srig.run(0.5)
    assert len(samples) >= 48
    last = samples[-1]
    assert (last.force_x_n, last.force_y_n, last.force_z_n) == (3.0, 4.0, 12.0)
    assert last.force_n == pytest.approx(13.0)  # sqrt(9 + 16 + 144)
    steps = [b.t_s - a.t_s for a, b in zip(samples, samples[1:], strict=False)]
    assert all(s == pytest.approx(PERIOD_S, abs=1e-6) for s in steps)  # the firmware's clock, not arrival
    assert samples[-1].t_s <= srig.clock.now() + 1e-9  # never dated after it arrived
    assert srig.sensor.read_latest() is None  # nothing new since
    assert srig.sensor.poll_error() is None


def test_tare_zeroes_each_axis(srig):
    srig.force = [1.0, -2.0, 2.0]
    srig.run(0.3)
    srig.sensor.tare()
    assert srig.run(0.05)[-1].force_n == pytest.approx(0.0, abs=1e-9)
    srig.force = [1.0, -2.0, 7.0]
    last = srig.run(0.05)[-1]
    assert last.force_z_n == pytest.approx(5.0) and last.force_n == pytest.approx(5.0)


def test_scale_calibration_with_a_known_weight(srig):
    srig.force = [0.2, 0.0, 0.0]  # raw counts at rest
    srig.run(0.3)
    srig.sensor.tare()
    srig.force = [5.2, 0.0, 0.0]  # a 10 N weight reads 5 counts above rest
    srig.run(0.6)
    assert srig.sensor.calibrate_scale("x", 10.0) == pytest.approx(2.0)
    assert srig.run(0.05)[-1].force_x_n == pytest.approx(10.0)
    with pytest.raises(DeviceError, match="does not respond"):
        srig.sensor.calibrate_scale("y", 10.0)
    with pytest.raises(ValueError, match="axis"):
        srig.sensor.calibrate_scale("w", 10.0)


def test_drift_check_at_rest(srig):
    srig.force = [0.0, 0.0, 1.0]
    srig.run(5.0)
    report = srig.sensor.drift_check(duration_s=5.0)
    assert report.ok and report.drift_n_per_s == pytest.approx(0.0, abs=1e-9)
    t0 = srig.clock.now()
    for _ in range(500):  # drifts by 0.2 N/s
        srig.force = [0.0, 0.0, 1.0 + 0.2 * (srig.clock.now() - t0)]
        srig.run(PERIOD_S)
    report = srig.sensor.drift_check(duration_s=4.0)
    assert not report.ok and report.drift_n_per_s == pytest.approx(0.2, rel=0.02)
    assert "OUTSIDE" in report.message


def test_sample_rate_check_from_timestamps():
    r = SensorRig(emulator_period_s=0.02)
    r.emu.announce = False  # the firmware does not declare its rate; the timestamps tell
    try:
        r.run(1.0)
        report = r.sensor.sample_rate_check()
        assert not report.ok and report.measured_hz == pytest.approx(50.0)
        r.run(1.5)
        assert "50.0 Hz" in (r.sensor.poll_error() or "")
    finally:
        r.close()


def test_declared_rate_mismatch_is_refused():
    r = SensorRig(emulator_period_s=0.02)
    try:
        r.run(0.1)
        assert "firmware streams at 50 Hz" in (r.sensor.poll_error() or "")
    finally:
        r.close()


def test_good_rate_passes(srig):
    srig.run(2.5)
    report = srig.sensor.sample_rate_check()
    assert report.ok and report.measured_hz == pytest.approx(100.0) and report.lost == 0


def test_lines_that_turn_to_nonsense(srig):
    srig.run(0.2)
    srig.emu.nonsense = True
    srig.run(0.02)
    assert "garbage" in (srig.sensor.poll_error() or "")


def test_lines_that_stop(srig):
    srig.run(0.2)
    assert srig.sensor.poll_error() is None
    srig.emu.streaming = False
    srig.run(0.06)
    assert "no sample for" in (srig.sensor.poll_error() or "")


def test_port_lost(srig):
    srig.run(0.1)
    srig.pty.close()
    assert "lost" in (srig.sensor.poll_error() or "")


def test_stop_button(srig):
    srig.run(0.1)
    assert not srig.sensor.button.stop_requested()
    srig.button_down = True
    srig.run(0.02)
    assert srig.sensor.button.stop_requested()


def test_timestamp_wrap_and_backwards():
    clock = ManualClock()
    pty = PseudoTerminal()
    sensor = LineForceSensor(pty.path, clock, sample_period_s=PERIOD_S)
    try:
        sensor.open()
        pty.write(b"\nS 0 4294960000 0 0 1\nS 1 2704 0 0 1\n")  # 2^32 - 7296 us, then wrapped: +10 ms
        clock.advance(0.001)
        import select
        select.select([sensor._port.fileno()], [], [], 0.01)
        sample = sensor.read_latest()
        assert sample is not None and sensor.poll_error() is None
        assert sensor.sample_rate_check().samples == 2
        hist = sensor._history
        assert hist[1][0] - hist[0][0] == pytest.approx(0.01)
        pty.write(b"S 2 1000 0 0 1\n")  # backwards by 1.7 ms: not a wrap
        select.select([sensor._port.fileno()], [], [], 0.01)
        assert "backwards" in (sensor.poll_error() or "")
    finally:
        sensor.close()
        pty.close()


def test_sensor_settings_are_checked():
    with pytest.raises(ValueError, match="resultant"):
        LineForceSensor("loop://", resultant="sum")
    with pytest.raises(ValueError, match="scale"):
        LineForceSensor("loop://", scale=(1.0, 0.0, 1.0))


# --- stimulator ------------------------------------------------------------------------------------------

class StimRig:
    def __init__(self) -> None:
        self.clock = ManualClock(10.0)
        self.pty = PseudoTerminal()
        self.emu = LineStimulatorEmulator(self.pty, self.clock)
        self.stim = LineStimulator(self.pty.path, self.clock)
        self.stim.open()
        self.pump()

    def pump(self) -> None:
        import select
        for _ in range(3):
            self.pty.wait_readable(0.002)
            self.emu.service()
            port = self.stim._port
            if port is not None:
                select.select([port.fileno()], [], [], 0.002)
            self.stim.poll_error()

    def tick(self, intensity: float | None, keep_alive: bool = True) -> None:
        self.clock.advance(PERIOD_S)
        if intensity is not None:
            self.stim.write(intensity)
        if keep_alive:
            self.stim.keep_alive()
        self.pump()

    def close(self) -> None:
        self.stim.close()
        self.pty.close()


@pytest.fixture
def trig():
    r = StimRig()
    yield r
    r.close()


def test_stimulator_is_a_stimulator(trig):
    assert isinstance(trig.stim, Stimulator)
    assert trig.stim.unit == "%" and trig.stim.intensity_range == (0.0, 100.0)


def test_write_applies_and_is_acknowledged(trig):
    trig.tick(42.5)
    assert trig.emu.intensity == 42.5 and trig.stim.applied_intensity == 42.5
    assert trig.emu.received == ["I?", "X 0", "P 1 42.5 200"]  # open asks and zeroes, then the write
    assert trig.stim.poll_error() is None


def test_lease_keeps_it_on_only_while_the_tick_runs(trig):
    trig.tick(30)
    for _ in range(200):  # 2 s of ticks without a new value: keep_alive repeats P every 50 ms
        trig.tick(None)
    assert trig.emu.intensity == 30 and trig.emu.lease_expiries == 0
    powers = [line for line in trig.emu.received if line.startswith("P ")]
    assert 38 <= len(powers) <= 42
    # the loop freezes: the firmware stops by itself when the lease runs out
    for _ in range(19):
        trig.clock.advance(PERIOD_S)
        trig.emu.service()
    assert trig.emu.intensity == 30  # 190 ms after the last P (at most 50 ms before the freeze) ...
    for _ in range(8):
        trig.clock.advance(PERIOD_S)
        trig.emu.service()
    assert trig.emu.intensity == 0 and trig.emu.lease_expiries == 1  # ... and off within 200 ms of it


def test_missing_acknowledgement_is_a_fault(trig):
    trig.tick(20)
    trig.emu.respond = False
    for _ in range(12):
        trig.tick(25)
    error = trig.stim.poll_error()
    assert error is not None and "no acknowledgement" in error and "100 ms" in error
    assert trig.emu.intensity == 0  # the fault sent X


def test_firmware_error_is_a_fault(trig):
    trig.tick(20)
    trig.pty.write(b"E over-current on channel 1\n")
    trig.tick(20)
    assert "over-current" in (trig.stim.poll_error() or "")


def test_applying_more_than_commanded_is_a_fault(trig):
    trig.emu.respond = False
    trig.tick(20)
    seq = int(trig.emu.received[-1].split()[1])
    trig.pty.write(f"A {seq} 35\n".encode())  # 20 commanded, "35 applied" answered
    trig.tick(None)
    assert "applies 35" in (trig.stim.poll_error() or "")


def test_stop_is_immediate(trig):
    trig.tick(60)
    trig.stim.stop()
    trig.pump()
    assert trig.emu.intensity == 0 and trig.emu.received[-1].startswith("X ")


def test_second_station_refused(trig):
    with pytest.raises(DeviceError, match="already in use"):
        LineStimulator(trig.pty.path, trig.clock).open()


def test_out_of_range_and_nan(trig):
    trig.tick(250)
    assert trig.emu.intensity == 100  # clamped to the range
    trig.tick(math.nan)
    assert "not a number" in (trig.stim.poll_error() or "") and trig.emu.intensity == 0
