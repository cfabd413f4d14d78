"""Each fault kind of DESIGN.md section 3, while a procedure stimulates: zero on the tick that sees it,
the procedure aborted with its reason, every sample up to the fault kept (issue 5, "Done when")."""

from __future__ import annotations

import math

import pytest

from fesdash.runtime import events as ev
from fesdash.runtime.events import StationRefused
from tests.runtime.conftest import Rig

SETTLE = 50  # ticks of rest before a procedure stimulates (0.5 s at 100 Hz)


def stimulating_rig(ticks: int = 30) -> Rig:
    rig = Rig()
    rig.open()
    rig.cmd("start_max_voltage_test", trial_id=7, start=20.0, step=5.0, step_duration_s=2.0)
    rig.tick(SETTLE + ticks)
    assert rig.stim.output == 20.0
    return rig


def inject(rig: Rig, kind: str) -> float:
    """Set up the fault; return the lateness to give the next tick."""
    if kind == "nan":
        rig.sensor.force_n = math.nan
    elif kind == "out_of_range":
        rig.sensor.force_n = 5000.0
    elif kind == "stimulator_error":
        rig.stim.error = "electrode disconnected"
    elif kind == "sensor_error":
        rig.sensor.error = "garbage on the serial line"
    elif kind == "sensor_disconnect":
        rig.sensor.raise_next = True
    elif kind == "write_fails":
        rig.stim.fail_writes = True
    elif kind == "force_cap":
        rig.cmd("set_limits", force_cap_n=5.0)
        rig.sensor.force_n = 6.0
    elif kind == "late":
        return 0.05
    return 0.0


REASONS = {
    "nan": "invalid reading", "out_of_range": "outside the sensor's range",
    "stimulator_error": "electrode disconnected", "sensor_error": "garbage on the serial line",
    "sensor_disconnect": "The force sensor failed", "write_fails": "The stimulator failed",
    "force_cap": "above the force cap", "late": "ms late",
}


@pytest.mark.parametrize("kind", sorted(REASONS))
def test_fault_zeroes_on_the_next_tick_aborts_and_keeps_samples(kind):
    rig = stimulating_rig()
    n_before = len(rig.sink.samples)
    lateness = inject(rig, kind)
    rec = rig.tick(1, lateness_s=lateness)
    assert rig.stim.output == 0.0
    assert rec["stimulation"] == 0.0 and rec["flags"] & ev.FLAG_FAULT
    aborted = [e for e in rig.sink.events if e["kind"] == "procedure_aborted"]
    assert len(aborted) == 1 and aborted[0]["trial_id"] == 7
    assert REASONS[kind] in aborted[0]["reason"]
    faults = [e for e in rig.sink.events if e["kind"] == "fault"]
    assert faults and REASONS[kind] in faults[0]["reason"]
    # every tick's record is there, in order, the ones before the fault still stimulating
    samples = rig.sink.samples
    assert len(samples) == n_before + 1
    assert [s["seq"] for s in samples] == list(range(len(samples)))
    assert samples[-2]["stimulation"] == 20.0 and samples[-2]["trial_id"] == 7
    # the fault event comes after the samples before it
    assert rig.sink.events.index(faults[0]) > 0
    # zero until released, and nothing restarts by itself
    for _ in range(20):
        rig.tick()
        assert rig.stim.output == 0.0
    assert rig.station.state() == "fault"
    with pytest.raises(StationRefused) as info:
        rig.cmd("start_max_voltage_test", trial_id=8)
    assert info.value.code == 409 and "fault" in info.value.reason


def test_a_silent_sensor_faults_once_its_newest_sample_is_too_old_and_within_100_ms():
    rig = stimulating_rig()
    monitor = rig.station.session.monitor
    last_taken = rig.station.t_s        # the double dates each sample at the tick that reads it
    rig.sensor.silent = True
    ticks = 0
    while rig.stim.output > 0.0:
        rig.tick()
        ticks += 1
        assert ticks < 100
    silent_s = ticks * 0.01
    # tolerated exactly while the newest sample is no older than the bound, stopped on the next tick ...
    assert silent_s - 0.01 <= monitor.stale_after_s + 1e-9 < silent_s
    assert rig.station.t_s - last_taken == pytest.approx(silent_s)
    # ... which is well within the 100 ms a silent sensor must be caught in (docs/safety.md)
    assert silent_s <= 0.06 + 1e-9
    reason = next(e["reason"] for e in rig.sink.events if e["kind"] == "procedure_aborted")
    assert "No force reading" in reason


def test_stale_bound_is_three_slower_periods_plus_a_tick_plus_the_transport_allowance():
    rig = Rig()
    rig.open()
    assert rig.station.session.monitor.stale_after_s == pytest.approx(0.03 + 0.01 + 0.01)
    from fesdash.runtime.monitor import stale_after_s
    assert stale_after_s(0.02, 0.01) == pytest.approx(0.06 + 0.01 + 0.01)   # a slower sensor: its periods
    assert stale_after_s(0.01, 0.001) == pytest.approx(0.03 + 0.001 + 0.01)  # a 1 kHz loop


def test_release_is_refused_while_the_cause_persists_then_accepted():
    rig = stimulating_rig()
    rig.sensor.force_n = math.nan
    rig.tick()
    with pytest.raises(StationRefused, match="still present"):
        rig.cmd("release_estop", user="dr-a")
    rig.sensor.force_n = 0.0
    rig.tick()
    rig.cmd("release_estop", user="dr-a")
    assert rig.station.state() == "idle"
    rig.cmd("start_max_voltage_test", trial_id=9, start=20.0)
    rig.tick(SETTLE + 5)
    assert rig.stim.output > 0


def test_a_problem_while_idle_latches_nothing_but_refuses_a_start():
    rig = Rig()
    rig.open()
    rig.sensor.force_n = math.nan
    rig.tick(3)
    assert rig.station.state() == "idle" and rig.station.gate.fault_reason is None
    with pytest.raises(StationRefused, match="inputs are not ready") as info:
        rig.cmd("start_max_voltage_test", trial_id=1)
    assert info.value.code == 409
    rig.sensor.force_n = 0.0
    rig.tick()
    rig.cmd("start_max_voltage_test", trial_id=1)


def test_estop_zeroes_before_the_next_tick_and_aborts():
    rig = stimulating_rig()
    rig.cmd("estop", source="keyboard")
    assert rig.stim.output == 0.0                                   # at once
    rec = rig.tick()
    assert rec["stimulation"] == 0.0 and rec["flags"] & ev.FLAG_ESTOP
    aborted = [e for e in rig.sink.events if e["kind"] == "procedure_aborted"]
    assert aborted and "Emergency stop (keyboard)" in aborted[0]["reason"]
    assert rig.station.status()["state"] == "estop"
    with pytest.raises(StationRefused, match="emergency stop is latched"):
        rig.cmd("start_max_voltage_test", trial_id=2)
    rig.cmd("release_estop", user="dr-a")
    assert rig.station.status()["state"] == "idle"


def test_estop_without_a_session_latches_the_next_session():
    rig = Rig()
    rig.cmd("estop", source="cli")
    assert rig.station.state() == "estop"
    rig.open()
    assert rig.station.state() == "estop" and rig.station.gate.estop_source == "cli"
    rig.cmd("release_estop", user="dr-a")
    assert rig.station.state() == "idle"


def test_a_procedure_that_raises_is_a_fault():
    from fesdash.runtime.procedures.base import Procedure

    class Broken(Procedure):
        def on_step(self, t_s, force_n, applied_last, ceiling):
            raise ZeroDivisionError("boom")

    rig = Rig()
    rig.open()
    rig.station.start_procedure(Broken(trial_id=3, period_s=0.01, settle=False))
    rig.tick()
    assert rig.station.gate.fault_reason.startswith("The procedure failed: ZeroDivisionError")
    assert rig.sink.events[-1]["kind"] == "procedure_aborted"


@pytest.mark.parametrize(("speed", "lateness_s", "faults"), [
    (1.0, 0.029, False), (1.0, 0.031, True),      # real time: three 10 ms periods
    (20.0, 0.002, False),                         # 4 wall periods of 0.5 ms: jitter, not a fault
    (20.0, 0.029, False), (20.0, 0.031, True),    # a stall that would matter at real time still faults
    (0.5, 0.031, False), (0.5, 0.061, True),      # slow motion: three of its 20 ms wall periods
])
def test_the_late_tick_rule_is_the_real_periods_whatever_the_speed(speed, lateness_s, faults):
    rig = Rig()
    rig.station = type(rig.station)(0.01, rig.bus, rig.opener, wall_period_s=0.01 / speed, speed=speed)
    rig.open()
    rig.cmd("start_max_voltage_test", trial_id=7, start=20.0, step=5.0, step_duration_s=2.0)
    rig.tick(SETTLE + 30)
    rec = rig.tick(1, lateness_s=lateness_s)
    assert (rig.station.state() == "fault") is faults
    assert (rec["stimulation"] == 0.0) is faults
    assert bool(rec["flags"] & ev.FLAG_LATE) is (lateness_s > 0.01 / speed)   # late is always flagged
