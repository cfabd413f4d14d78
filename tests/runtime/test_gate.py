"""The safety gate's rules one at a time, with a recording stimulator (DESIGN.md section 3)."""

from __future__ import annotations

import math

import pytest

from fesdash.runtime import events as ev
from fesdash.runtime.gate import SafetyGate
from tests.runtime.doubles import RecordingStimulator

H = 0.01


class Events(list):
    def __call__(self, kind, reason=None, t_s=None, **fields):
        self.append({"kind": kind, "reason": reason, **fields})

    def kinds(self):
        return [e["kind"] for e in self]


def make(maximum=100.0, **kw):
    stim = RecordingStimulator(maximum)
    events = Events()
    return SafetyGate(stim, H, events, **kw), stim, events


def test_nothing_passes_before_a_tolerance_is_known():
    gate, stim, events = make()
    assert gate.ceiling == 0.0
    out = gate.apply(50.0, 0.0)
    assert out.written == 0.0 and stim.writes == [0.0] and out.flags & ev.FLAG_CLAMPED
    assert events.kinds() == ["clamp"] and "max-voltage test" in events[0]["cause"]


def test_ceiling_is_the_lowest_of_device_tolerance_and_cap():
    gate, stim, _ = make(maximum=80.0)
    gate.tolerated_max = 90.0
    assert gate.ceiling == 80.0                    # the device's range
    gate.tolerated_max = 60.0
    assert gate.ceiling == 60.0                    # the participant's tolerance
    gate.clinician_cap = 45.0
    assert gate.ceiling == 45.0                    # the clinician's cap
    gate.test_ceiling = 70.0                       # during the max-voltage test: its own ceiling
    assert gate.ceiling == 45.0
    gate.clinician_cap = None
    assert gate.ceiling == 70.0


def test_charge_density_limits_current_controlled_devices_only():
    gate, stim, _ = make(maximum=120.0)
    gate.tolerated_max = 120.0
    gate.electrode_area_cm2 = 25.0
    assert gate.ceiling == 120.0                   # unit "%": no current density
    stim.unit = "mA"
    gate.unit = "mA"
    assert gate.ceiling == pytest.approx(50.0)     # 2 mA/cm^2 x 25 cm^2


def test_increases_are_slew_limited_and_decreases_are_not():
    gate, stim, _ = make(slew_per_s=100.0)        # 1 % per tick
    gate.tolerated_max = 100.0
    outs = [gate.apply(30.0, k * H).written for k in range(40)]
    assert outs[:3] == pytest.approx([1.0, 2.0, 3.0])
    assert outs[29] == pytest.approx(30.0) and outs[-1] == pytest.approx(30.0)
    assert gate.apply(5.0, 1.0).written == 5.0    # going down is immediate


def test_default_slew_is_the_full_range_in_a_quarter_second():
    gate, _, _ = make()
    assert gate.slew_step == pytest.approx(100.0 / 0.25 * H)


def test_a_normal_stop_ramps_down_linearly_within_one_second():
    gate, stim, events = make(slew_per_s=1e6)
    gate.tolerated_max = 100.0
    gate.apply(80.0, 0.0)
    gate.begin_stop("stopped by the clinician", 0.0)
    outs = [gate.apply(None, (k + 1) * H).written for k in range(150)]
    assert all(b <= a for a, b in zip(outs, outs[1:], strict=False))
    first_zero = outs.index(0.0)
    assert first_zero == 99                       # 80 -> 0 in 100 ticks = 1 s
    assert outs[49] == pytest.approx(40.0)        # linear
    assert "stop" in events.kinds()


def test_estop_zeroes_at_once_and_latches_until_release():
    gate, stim, events = make(slew_per_s=1e6)
    gate.tolerated_max = 100.0
    gate.apply(60.0, 0.0)
    gate.estop("api", 0.005)
    assert stim.output == 0.0 and stim.stops == 1  # before the next tick
    for k in range(20):
        out = gate.apply(60.0, (k + 1) * H)
        assert out.written == 0.0 and out.flags & ev.FLAG_ESTOP
    assert gate.release("dr-a", 0.3)
    assert not gate.release("dr-a", 0.3)          # nothing left to release
    assert gate.apply(60.0, 0.31).written == 60.0
    assert events.kinds().count("estop") == 1 and "release" in events.kinds()


def test_a_fault_keeps_its_first_reason():
    gate, stim, events = make()
    gate.fault("first cause", 0.0)
    gate.fault("second", 0.01)
    assert gate.fault_reason == "first cause"
    assert [e["reason"] for e in events if e["kind"] == "fault"] == ["first cause"]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "12", None])
def test_invalid_commands_fault(bad):
    gate, stim, events = make()
    gate.tolerated_max = 50.0
    gate.apply(10.0, 0.0)
    out = gate.apply(bad, H)
    if bad is None:                               # None is "nothing asked": zero, no fault
        assert out.written == 0.0 and gate.fault_reason is None
    else:
        assert out.written == 0.0 and gate.fault_reason and "invalid command" in gate.fault_reason


def test_negative_commands_become_zero():
    gate, _, _ = make()
    gate.tolerated_max = 50.0
    out = gate.apply(-3.0, 0.0)
    assert out.written == 0.0 and out.flags & ev.FLAG_NEGATIVE and gate.fault_reason is None


def test_a_failing_write_is_a_fault_and_the_device_is_stopped():
    gate, stim, events = make()
    gate.tolerated_max = 50.0
    gate.apply(3.0, 0.0)
    stim.fail_writes = True
    out = gate.apply(3.0, H)
    assert out.written == 0.0 and stim.output == 0.0 and stim.stops == 1
    assert "The stimulator failed" in gate.fault_reason


def test_keep_alive_is_fed_from_every_tick():
    gate, stim, _ = make()
    for k in range(7):
        gate.apply(None, k * H)
    assert stim.keep_alives == 7 and len(stim.writes) == 7


def test_the_dose_limit_ramps_down_and_holds_zero():
    gate, stim, events = make(slew_per_s=1e6, max_stimulation_s=0.5)
    gate.tolerated_max = 100.0
    outs = [gate.apply(40.0, k * H).written for k in range(200)]
    assert outs[49] == 40.0                       # 50 ticks of stimulation = 0.5 s
    assert gate.dose_exhausted
    assert max(outs[50:]) <= 40.0 and outs[-1] == 0.0
    assert all(b <= a for a, b in zip(outs[49:], outs[50:], strict=False))
    assert any("maximum stimulation time" in (e["reason"] or "") for e in events)
    assert gate.stimulation_s < 0.5 + 1.0 + 2 * H  # the ramp (<= 1 s) is the only stimulation after it


def test_clamps_are_counted_per_episode_with_an_event_each():
    gate, _, events = make(slew_per_s=1e6)
    gate.tolerated_max = 20.0
    for k, cmd in enumerate([30, 30, 30, 10, 25, 25, 10]):
        gate.apply(float(cmd), k * H)
    assert gate.clamp_count == 2 and gate.clamped_ticks == 5
    assert events.kinds().count("clamp") == 2
    assert "tolerated maximum" in events[0]["reason"]


def test_bad_construction_is_refused_naming_the_field():
    with pytest.raises(ValueError, match="intensity_range"):
        make(maximum=0.0)
    with pytest.raises(ValueError, match="slew_per_s"):
        make(slew_per_s=-1.0)
    with pytest.raises(ValueError, match="ramp_down_s"):
        make(ramp_down_s=0.0)
