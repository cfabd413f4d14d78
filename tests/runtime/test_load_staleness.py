"""Staleness judged on the data's own time (issue 11, finding 9): under a station's ordinary load the kernel
held a serial sensor's bytes back for up to 76 ms while the sensor had sent every sample on time, and the
old rule ("no sample received for 3 periods") faulted. The rule now bounds the age of the newest sample by
when it was taken (``runtime.monitor``); a sensor that really goes silent is still stopped, within 100 ms.

Virtual time only: ticks and sample times are given by hand, nothing here depends on the machine's speed.
"""

from __future__ import annotations

import pytest

from fesdash.devices.base import ForceSample
from fesdash.runtime.core import LATE_TICK_PERIODS
from fesdash.runtime.monitor import SILENCE_DEADLINE_S, InputMonitor, stale_after_s
from tests.runtime.conftest import Rig

H = 0.01  # loop and sensor period (100 Hz)


def sample(t_s: float, force_n: float = 0.0) -> ForceSample:
    return ForceSample(t_s, force_n, 0.0, 0.0, force_n)


def test_samples_taken_on_time_but_delivered_late_are_not_stale():
    """Four ticks find nothing (the kernel holds the bytes), then the held samples arrive together with
    their own, on-time, dates. The old rule said "No force reading for 40 ms" on the fourth empty tick."""
    m = InputMonitor(H, H, start_s=0.0)
    for k in range(1, 11):
        assert m.update(sample(k * H - 0.002), k * H) is None       # taken 2 ms before each tick
    for k in range(11, 15):                                          # nothing reaches the tick
        assert m.update(None, k * H) is None, k
    assert m.age_s(14 * H) == pytest.approx(0.042)
    assert m.update(sample(15 * H - 0.002), 15 * H) is None        # the newest of the held ones
    assert m.age_s(15 * H) == pytest.approx(0.002)


def test_a_sensor_that_goes_silent_is_caught_at_the_bound_and_within_100_ms():
    bound = stale_after_s(H, H)
    assert bound == pytest.approx(0.05)
    m = InputMonitor(H, H, start_s=0.0)
    t_last = 1.0
    assert m.update(sample(t_last), t_last) is None
    k, reason = 0, None
    while reason is None:
        k += 1
        reason = m.update(None, t_last + k * H)
        if reason is None:
            assert m.age_s(t_last + k * H) <= bound + 1e-9       # tolerated only within the bound
    t_detect = t_last + k * H
    assert "No force reading" in reason and "limit is 50 ms" in reason
    assert t_detect - t_last == pytest.approx(bound + H)         # the first tick past the bound
    # a tick may run up to the late-tick limit behind its time without a fault of its own: even then the
    # silence is caught within the 100 ms the station promises (docs/safety.md)
    assert t_detect - t_last + LATE_TICK_PERIODS * H <= SILENCE_DEADLINE_S + 1e-9


@pytest.mark.parametrize(("sensor_period_s", "loop_period_s"), [(0.01, 0.01), (0.01, 0.001), (0.005, 0.01)])
def test_the_bound_keeps_a_silence_within_100_ms_at_the_stations_rates(sensor_period_s, loop_period_s):
    bound = stale_after_s(sensor_period_s, loop_period_s)
    assert bound >= 3 * max(sensor_period_s, loop_period_s)                # 3 lost samples stay tolerated
    assert bound + loop_period_s + LATE_TICK_PERIODS * loop_period_s <= SILENCE_DEADLINE_S + 1e-9


def test_a_timestamp_ahead_of_the_station_clock_counts_as_arriving_now():
    """A sensor clock ahead of the station's cannot make a reading look fresh: the rule is never weaker
    than "nothing received for the bound"."""
    m = InputMonitor(H, H, start_s=0.0)
    assert m.update(sample(5.0), 1.0) is None          # dated 4 s in the future
    for k in range(1, 5):
        assert m.update(None, 1.0 + k * H) is None
    assert m.update(None, 1.0 + 5 * H) is None         # 50 ms: still within the bound
    assert m.update(None, 1.0 + 6 * H) is not None     # 60 ms after it arrived: stale


def test_samples_that_keep_arriving_but_arrive_old_are_stale():
    """Not caught by the old rule at all: every tick receives a sample, each 60 ms old."""
    m = InputMonitor(H, H, start_s=0.0)
    reasons = [m.update(sample(k * H - 0.06), k * H) for k in range(10, 20)]
    assert all(r is not None and "60 ms" in r for r in reasons)


def test_an_invalid_timestamp_is_an_invalid_reading():
    m = InputMonitor(H, H, start_s=0.0)
    assert "invalid reading (t_s" in (m.update(sample(float("nan")), 0.01) or "")


def test_the_age_at_every_tick_is_kept_for_the_loops_figures():
    m = InputMonitor(H, H, start_s=0.0)
    for k in range(1, 101):
        m.update(sample(k * H - 0.004), k * H)
    figures = m.age_json()
    assert figures["ticks"] == 100 and figures["limit_ms"] == pytest.approx(50.0)
    assert 3.9 <= figures["p50_ms"] <= 4.3 and figures["max_ms"] == pytest.approx(4.0)


# --- on the station: stimulating, the sensor's deliveries held back --------------------------------------

class HeldBackSensor:
    """A sensor that takes a sample every period, dated when taken, whose deliveries the "kernel" holds back
    now and then: ``hold(n)`` delivers nothing for ``n`` ticks, then the newest sample (taken on time)."""

    kind = "test"
    is_virtual = True
    sample_period_s = H

    def __init__(self, clock) -> None:
        self.clock = clock
        self.held = 0
        self.silent = False
        self.error = None

    def hold(self, ticks: int) -> None:
        self.held = ticks

    def open(self) -> None: ...

    def read_latest(self) -> ForceSample | None:
        if self.silent:
            return None
        if self.held > 0:
            self.held -= 1
            return None
        return sample(self.clock.now() - 0.002)   # taken 2 ms before the tick that reads it

    def tare(self) -> None: ...

    def poll_error(self) -> str | None:
        return self.error

    def close(self) -> None: ...


def stimulating_rig_with(sensor_factory) -> Rig:
    rig = Rig()
    rig.open()
    devices = rig.opener.last
    devices.sensor = sensor_factory(rig.station.clock)
    rig.cmd("start_max_voltage_test", trial_id=7, start=20.0, step=5.0, step_duration_s=30.0)
    rig.tick(80)
    assert rig.stim.output == 20.0, rig.station.status()
    return rig


def test_deliveries_held_back_by_the_kernel_do_not_stop_stimulation():
    rig = stimulating_rig_with(HeldBackSensor)
    for _ in range(20):          # 4 ticks without a delivery every 10 ticks, for 2 s
        rig.station.session.devices.sensor.hold(4)
        for _ in range(10):
            rig.tick()
            assert rig.stim.output > 0.0, rig.station.status()
    assert rig.station.state() == "stimulating"


def test_a_sensor_that_goes_silent_while_stimulating_stops_it_within_100_ms():
    rig = stimulating_rig_with(HeldBackSensor)
    t_last = rig.station.t_s - 0.002          # the newest sample's own time
    rig.station.session.devices.sensor.silent = True
    while rig.stim.output > 0.0:
        rig.tick()
        assert rig.station.t_s - t_last < 0.2
    assert rig.station.state() == "fault"
    assert rig.station.t_s - t_last <= stale_after_s(H, H) + H + 1e-9
    assert rig.station.t_s - t_last + LATE_TICK_PERIODS * H <= SILENCE_DEADLINE_S + 1e-9
    aborted = [e for e in rig.sink.events if e["kind"] == "procedure_aborted"]
    assert aborted and "No force reading" in aborted[-1]["reason"]
