"""The virtual participant as station devices, on a manual (virtual) clock: nothing here sleeps."""

from __future__ import annotations

import pytest

from fesdash.devices.base import DeviceError, ForceSensor, ParticipantButton, Stimulator
from fesdash.devices.clock import ManualClock
from fesdash.devices.participants import load_participant
from fesdash.devices.virtual import VirtualParticipant
from fesdash.science.participant import SimulatedParticipant

H = 0.01


def _vp(**changes) -> tuple[VirtualParticipant, ManualClock]:
    clock = ManualClock(100.0)
    spec = load_participant("paper").replace(**changes)
    vp = VirtualParticipant(spec, clock, H, seed=11)
    vp.stimulator.open()
    vp.sensor.open()
    return vp, clock


def _tick(vp: VirtualParticipant, clock: ManualClock, u: float, keep_alive: bool = True):
    """One control tick as the runtime does it: advance the clock, read, keep-alive, write."""
    clock.advance(H)
    sample = vp.sensor.read_latest()
    if keep_alive:
        vp.stimulator.keep_alive()
    vp.stimulator.write(u)
    return sample


def test_satisfies_the_device_protocols() -> None:
    vp, _ = _vp()
    assert isinstance(vp.stimulator, Stimulator)
    assert isinstance(vp.sensor, ForceSensor)
    assert isinstance(vp.button, ParticipantButton)
    assert vp.stimulator.kind == "virtual" and vp.stimulator.unit == "%"
    assert vp.stimulator.intensity_range == (0.0, 100.0)
    assert vp.sensor.sample_period_s == H


def test_samples_equal_the_simulated_participant_with_zero_order_hold() -> None:
    vp, clock = _vp()
    ref = SimulatedParticipant(load_participant("paper"), H, seed=11)
    us = [0.0] * 20 + [40.0 + (k % 50) for k in range(600)]
    prev = 0.0
    for k, u in enumerate(us):
        sample = _tick(vp, clock, u)
        r = ref.step(prev)  # the intensity written at the previous tick was held over this period
        prev = u
        assert sample is not None
        assert sample.t_s == pytest.approx(100.0 + (k + 1) * H)
        assert sample.force_n == r.force_n
        assert sample.force_x_n == r.force_x_n and sample.force_z_n == r.force_z_n


def test_read_latest_gives_newest_once_and_none_between_periods() -> None:
    vp, clock = _vp(input_noise_std=0.0, sensor_noise_std=0.0)
    vp.stimulator.write(60.0)
    assert vp.sensor.read_latest() is None
    clock.advance(0.4 * H)
    assert vp.sensor.read_latest() is None
    clock.advance(2.6 * H)  # three whole periods now
    s = vp.sensor.read_latest()
    quiet = load_participant("paper").replace(input_noise_std=0.0, sensor_noise_std=0.0)
    ref = SimulatedParticipant(quiet, H)
    expected = [ref.step(60.0).force_n for _ in range(3)][-1]
    assert s.t_s == pytest.approx(100.03) and s.force_n == expected
    assert vp.sensor.read_latest() is None


def test_watchdog_zeroes_stimulation_without_keep_alive() -> None:
    vp, clock = _vp(input_noise_std=0.0)
    for _ in range(100):
        _tick(vp, clock, 60.0)             # 1 s with keep-alive
    t_last = clock.now()
    for _ in range(300):
        _tick(vp, clock, 60.0, keep_alive=False)
        if vp.intensity == 0.0:
            break
    # zero within a period after 1.2 s without keep-alive, not before
    assert vp.intensity == 0.0
    assert clock.now() - t_last == pytest.approx(1.2 + H, abs=1.5 * H)
    err = vp.stimulator.poll_error()
    assert err is not None and "keep-alive" in err
    assert vp.stimulator.poll_error() is None
    for _ in range(50):                      # latched: writes alone do not restart it
        _tick(vp, clock, 60.0, keep_alive=False)
    assert vp.intensity == 0.0
    _tick(vp, clock, 60.0)                   # keep-alive, then a deliberate write
    assert vp.intensity == 60.0


def test_keep_alive_every_tick_never_trips_and_idle_does_not_need_it() -> None:
    vp, clock = _vp()
    for _ in range(1000):
        _tick(vp, clock, 50.0)
    assert vp.intensity == 50.0 and vp.stimulator.poll_error() is None
    vp.stimulator.stop()
    for _ in range(500):
        _tick(vp, clock, 0.0, keep_alive=False)  # idle for 5 s, no keep-alive
    assert vp.stimulator.poll_error() is None
    _tick(vp, clock, 30.0)
    assert vp.intensity == 30.0


def test_stop_rests_the_muscle_even_with_input_noise() -> None:
    vp, clock = _vp(sensor_noise_std=0.0)
    for _ in range(300):
        _tick(vp, clock, 70.0)
    assert vp.last_reading.true_force_n > 5.0
    vp.stimulator.stop()
    for _ in range(3000):
        clock.advance(H)
        vp.sensor.read_latest()
    assert abs(vp.last_reading.true_force_n) < 1e-3
    # from rest: stimulation 0 never moves the muscle, whatever the input disturbance
    vp2, clock2 = _vp(sensor_noise_std=0.0)
    for _ in range(500):
        assert _tick(vp2, clock2, 0.0).force_n == 0.0


def test_button_asks_to_stop_above_tolerated_max_and_when_pressed() -> None:
    vp, clock = _vp()
    asked_at = None
    for k in range(200):
        u = float(k)
        _tick(vp, clock, u)
        if vp.button.stop_requested():
            asked_at = u
            break
    assert asked_at == 91.0  # the first intensity above the tolerated maximum of 90
    vp.stimulator.write(0.0)
    assert not vp.button.stop_requested()
    vp.press_stop()
    assert vp.button.stop_requested()
    assert not vp.button.stop_requested()


def test_tare_zeroes_the_present_reading() -> None:
    vp, clock = _vp(input_noise_std=0.0, sensor_noise_std=0.0)
    for _ in range(2000):
        _tick(vp, clock, 50.0)
    held = vp.last_reading.force_n
    vp.sensor.tare()
    s = _tick(vp, clock, 50.0)
    assert held > 4.0 and abs(s.force_n) < 1e-6 and abs(s.force_z_n) < 1e-6


def test_bad_writes_are_device_errors() -> None:
    clock = ManualClock()
    vp = VirtualParticipant(load_participant("paper"), clock, H)
    with pytest.raises(DeviceError, match="not open"):
        vp.stimulator.write(10.0)
    vp.stimulator.open()
    for bad in (-1.0, 100.5, float("nan")):
        with pytest.raises(DeviceError, match="outside"):
            vp.stimulator.write(bad)
    with pytest.raises(ValueError, match="period_s"):
        VirtualParticipant(load_participant("paper"), clock, 0.0)


def test_a_long_idle_gap_is_cheap() -> None:
    vp, clock = _vp()
    clock.advance(36_000.0)  # ten hours idle on a real clock would be 3.6 M periods
    s = vp.sensor.read_latest()
    assert s.t_s == pytest.approx(100.0 + 36_000.0)
