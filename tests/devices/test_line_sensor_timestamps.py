"""The line force sensor dates each sample by the firmware's clock (``t_us``), on the station's clock, never
after it arrived: bytes that the kernel held back keep the time they were taken, a sensor clock that runs a
little slow does not make the samples look older and older, and "the line went quiet" is judged on that age
(issue 11, finding 9). Virtual time (ManualClock); the bytes cross a real pseudo-terminal."""

from __future__ import annotations

import select

import pytest

from fesdash.devices.base import ForceSample
from fesdash.devices.clock import ManualClock
from fesdash.devices.emulators.line_devices import LineSensorEmulator
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.line_protocol.sensor import MAX_CLOCK_DRIFT, LineForceSensor, StationTime

H = 0.01


# --- the mapping alone ---------------------------------------------------------------------------------

def test_a_late_delivery_keeps_the_time_the_sample_was_taken():
    st = StationTime()
    for k in range(100):                       # delivered 1 ms after it was taken
        assert st.date(k * H, 50.0 + k * H + 0.001) == pytest.approx(50.0 + k * H + 0.001)
    for k in range(100, 108):                  # 8 held back, arriving with the last (up to 70 ms late)
        t = st.date(k * H, 50.0 + 107 * H + 0.001)
        # within the drift allowance (1000 ppm of 10 ms per late sample), not moved by the 80 ms
        assert t == pytest.approx(50.0 + k * H + 0.001, abs=1e-4)
    assert st.date(108 * H, 50.0 + 108 * H + 0.001) == pytest.approx(50.0 + 108 * H + 0.001, abs=1e-4)


def test_a_sample_is_never_dated_after_it_arrived():
    st = StationTime()
    arrivals = [50.0, 50.013, 50.021, 50.030, 50.041, 50.2, 50.201, 50.07]
    for k, arrival in enumerate(sorted(arrivals)):
        assert st.date(k * H, arrival) <= arrival + 1e-12


@pytest.mark.parametrize("ppm", [100.0, -100.0])
def test_a_sensor_clock_that_drifts_is_followed(ppm):
    """An hour at 100 Hz with the firmware's clock 100 ppm slow (or fast): a sample's age on arrival stays
    at the transport's 1 ms. With the smallest offset alone a slow clock would age them by 360 ms."""
    st = StationTime()
    rate = 1.0 - ppm * 1e-6                  # firmware seconds per station second
    worst = 0.0
    for k in range(0, 360_000, 7):           # every 7th sample of the hour is enough to see the trend
        t_station = k * H
        arrival = 50.0 + t_station + 0.001
        taken = st.date(t_station * rate, arrival)
        worst = max(worst, arrival - taken)
    assert worst < 0.002
    assert MAX_CLOCK_DRIFT >= 1e-4


def test_a_burst_of_late_deliveries_moves_the_dates_by_at_most_the_drift_allowance():
    st = StationTime()
    st.date(0.0, 50.001)
    for k in range(1, 101):                  # one second of deliveries all 70 ms late
        st.date(k * H, 50.0 + k * H + 0.070)
    assert st.offset_s - 50.001 <= MAX_CLOCK_DRIFT * 1.0 + 1e-9


# --- the driver over a pseudo-terminal ---------------------------------------------------------------------

class Rig:
    def __init__(self) -> None:
        self.clock = ManualClock(50.0)
        self.pty = PseudoTerminal()
        self.emu = LineSensorEmulator(self.pty, self.clock, self._source, sample_period_s=H)
        self.sensor = LineForceSensor(self.pty.path, self.clock, sample_period_s=H)
        self.sensor.open()

    def _source(self) -> ForceSample:
        return ForceSample(self.clock.now(), 1.0, 0.0, 0.0, 1.0)

    def tick(self, read: bool = True) -> ForceSample | None:
        self.clock.advance(H)
        self.emu.service()
        port = self.sensor._port
        select.select([port.fileno()], [], [], 0.002)   # let the kernel hand the bytes over (test only)
        return self.sensor.read_latest() if read else None

    def close(self) -> None:
        self.sensor.close()
        self.pty.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_bytes_read_late_keep_the_time_they_were_taken(rig):
    taken = []
    for _ in range(20):
        s = rig.tick()
        if s is not None:
            taken.append(s.t_s)
    assert taken and rig.clock.now() - taken[-1] < H + 1e-9
    for _ in range(4):                       # written on time, not read for 4 ticks
        rig.tick(read=False)
    newest = rig.sensor.read_latest()
    assert newest is not None
    assert newest.t_s == pytest.approx(rig.clock.now(), abs=1e-6)   # its own time, not the read's
    assert rig.sensor.poll_error() is None


def test_the_line_going_quiet_is_judged_on_the_newest_samples_age(rig):
    for _ in range(30):
        rig.tick()
    assert rig.sensor.poll_error() is None
    t_last = rig.sensor._latest.t_s
    rig.emu.streaming = False
    while rig.sensor.poll_error() is None:
        rig.tick()
        assert rig.clock.now() - t_last < 0.2
    assert "no sample for" in rig.sensor.poll_error()
    # the driver's own check (5 periods, at least 50 ms) comes at the runtime's bound or after it
    assert 0.05 < rig.clock.now() - t_last <= 0.05 + H + 1e-9
