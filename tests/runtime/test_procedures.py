"""The procedures as state machines on device doubles: the max-voltage test's rule for the tolerated
maximum, the identification run's record and alignment, the tracking run's preconditions."""

from __future__ import annotations

import pytest

from fesdash.devices.participants import load_participant
from fesdash.runtime.events import StationRefused
from fesdash.runtime.procedures.max_voltage import staircase_levels
from tests.runtime.conftest import Rig

SETTLE = 50
H = 0.01


class LinearMuscle:
    """The test sensor reads ``gain x`` the intensity written at the previous tick (one period's lag)."""

    def __init__(self, rig: Rig, gain: float = 0.3) -> None:
        self.rig, self.gain = rig, gain

    def tick(self, n: int = 1):
        rec = None
        for _ in range(n):
            self.rig.sensor.force_n = self.gain * self.rig.stim.output
            rec = self.rig.tick()
        return rec


def finished(rig: Rig, trial_id) -> dict:
    ends = [e for e in rig.sink.events if e["kind"] in ("procedure_finished", "procedure_aborted")
            and e["trial_id"] == trial_id]
    assert len(ends) == 1, rig.sink.kinds()
    return ends[0]


def test_staircase_ends_on_the_ceiling():
    assert staircase_levels(10, 5, 30) == [10, 15, 20, 25, 30]
    assert staircase_levels(10, 7, 30) == [10, 17, 24, 30]
    assert staircase_levels(30, 5, 30) == [30]


@pytest.mark.parametrize("mark_in_level, expected", [(0, None), (1, 10.0), (3, 20.0)])
def test_tolerance_is_the_last_level_held_before_the_mark(mark_in_level, expected):
    rig = Rig()
    rig.open()
    muscle = LinearMuscle(rig)
    rig.cmd("start_max_voltage_test", trial_id=1, start=10.0, step=5.0, step_duration_s=1.0, ceiling=60.0)
    muscle.tick(SETTLE + 100 * mark_in_level + 60)    # 0.6 s into level ``mark_in_level``
    rig.cmd("mark_tolerance")
    muscle.tick(200)
    end = finished(rig, 1)
    assert end["kind"] == "procedure_finished"
    assert end["result"]["tolerated_max"] == expected
    assert end["result"]["ended_by"] == "tolerance_marked"
    assert rig.station.gate.tolerated_max == expected
    assert rig.station.session.max_voltage_done is (expected is not None)
    assert rig.stim.output == 0.0                     # ramped down
    levels = end["result"]["levels"]
    assert [lv["held"] for lv in levels] == [True] * mark_in_level + [False]
    for lv in levels[:mark_in_level]:                 # settled force of a held level: gain x intensity
        assert lv["force_n"] == pytest.approx(0.3 * lv["intensity"], abs=1e-9)


def test_holding_the_ceiling_unmarked_makes_it_the_tolerance():
    rig = Rig()
    rig.open()
    muscle = LinearMuscle(rig)
    rig.cmd("start_max_voltage_test", trial_id=2, start=10.0, step=10.0, step_duration_s=0.5, ceiling=35.0)
    muscle.tick(SETTLE + 4 * 50 + 150)
    end = finished(rig, 2)
    assert end["result"]["tolerated_max"] == 35.0 and end["result"]["ended_by"] == "ceiling_reached"
    assert max(rig.stim.writes) == 35.0
    assert [lv["intensity"] for lv in end["result"]["levels"]] == [10.0, 20.0, 30.0, 35.0]
    assert end["result"]["first_force_level"] == 10.0


def test_the_virtual_participant_asks_to_stop_by_itself():
    from fesdash.devices.virtual import VirtualParticipant
    from fesdash.runtime.core import DeviceSet

    rig = Rig()
    spec = load_participant("paper")

    def opener(device, participant, clock, period_s):
        vp = VirtualParticipant(spec, clock, period_s, seed=1)
        vp.stimulator.open()
        return DeviceSet(vp.stimulator, vp.sensor, vp.button, True)

    rig.station.opener = opener
    rig.cmd("open_session", session_id=1)
    rig.cmd("start_max_voltage_test", trial_id=3, step_duration_s=1.0)
    for _ in range(5000):
        rig.tick()
        if rig.station.procedure is None:
            break
    end = finished(rig, 3)
    assert end["result"]["ended_by"] == "participant_stop"
    assert end["result"]["tolerated_max"] == spec.tolerated_max == 90.0
    assert "participant_stop" in rig.sink.kinds()
    forces = [lv["force_n"] for lv in end["result"]["levels"] if lv["held"]]
    assert forces[-1] > 20.0 and forces[0] < 1.0       # a first look at t_min and at saturation


def test_max_voltage_parameters_are_checked():
    rig = Rig()
    rig.open()
    bad = [({"start": -1}, "start"), ({"step": 0}, "step"), ({"ceiling": 150}, "ceiling"),
           ({"start": 80, "ceiling": 50}, "start"), ({"step_duration_s": 0.01}, "step_duration_s")]
    for kwargs, match in bad:
        with pytest.raises(StationRefused, match=match) as info:
            rig.cmd("start_max_voltage_test", trial_id=1, **kwargs)
        assert info.value.code == 422
    rig.cmd("set_limits", clinician_cap=40.0)
    with pytest.raises(StationRefused, match="clinician's cap"):
        rig.cmd("start_max_voltage_test", trial_id=1, ceiling=50)


def with_tolerance(tolerated: float = 60.0) -> tuple[Rig, LinearMuscle]:
    rig = Rig()
    rig.open()
    muscle = LinearMuscle(rig)
    rig.cmd("start_max_voltage_test", trial_id="mvt", start=tolerated, step=10.0, step_duration_s=0.2,
            ceiling=tolerated)
    muscle.tick(SETTLE + 20 + 120)
    assert rig.station.gate.tolerated_max == tolerated
    return rig, muscle


def test_identification_plays_the_experiment_and_records_applied_and_force_aligned_end():
    from fesdash.science.identification import identification_experiment

    rig, muscle = with_tolerance(60.0)
    rig.cmd("start_identification", trial_id="id", mode="full")
    plan = identification_experiment(60.0, H)
    muscle.tick(SETTLE + len(plan) + 200)
    end = finished(rig, "id")
    r = end["result"]
    assert end["kind"] == "procedure_finished" and r["alignment"] == "end" and r["mode"] == "full"
    assert len(r["u"]) == len(r["force_n"]) == len(plan)
    assert max(r["u"]) <= 60.0
    # u is what the gate let through (the plan, slew-limited on its jumps): force = gain x u, same index
    assert r["force_n"] == pytest.approx([0.3 * u for u in r["u"]])
    assert r["u"][-1] == pytest.approx(plan[-1])
    slew = 100.0 / 0.25 * H
    assert all(b - a <= slew + 1e-9 for a, b in zip(r["u"], r["u"][1:], strict=False))


def test_identification_preconditions():
    rig = Rig()
    rig.open()
    with pytest.raises(StationRefused, match="max-voltage test") as info:
        rig.cmd("start_identification", trial_id=1, mode="full")
    assert info.value.code == 409
    rig, _ = with_tolerance()
    with pytest.raises(StationRefused, match="mode") as info:
        rig.cmd("start_identification", trial_id=1, mode="fast")
    assert info.value.code == 422
    with pytest.raises(StationRefused, match="full identification") as info:
        rig.cmd("start_identification", trial_id=1, mode="irc")
    assert info.value.code == 409


def _paper_model() -> dict:
    return load_participant("paper").model.to_json()


def test_tracking_preconditions_are_refused_with_sentences():
    rig = Rig()
    rig.open()
    step = {"kind": "step", "amplitude": 10}
    m = _paper_model()
    with pytest.raises(StationRefused, match="max-voltage test") as info:
        rig.cmd("start_tracking", trial_id=1, controller="pid", reference_json=step, duration_s=7,
                model_json=m)
    assert info.value.code == 409
    rig, _ = with_tolerance(90.0)
    cases = [
        (dict(controller="nope", reference_json=step, duration_s=7, model_json=m), 422, "controller"),
        (dict(controller="pid", reference_json=step, duration_s=7, model_json=None), 409, "identification"),
        (dict(controller="pid", reference_json={"kind": "step"}, duration_s=7, model_json=m), 422,
         "amplitude"),
        (dict(controller="pid", reference_json={"kind": "step", "amplitude": 26}, duration_s=7,
              model_json=m), 422, "more than this participant can give"),
        (dict(controller="pid", reference_json=step, duration_s=-1, model_json=m), 422, "duration_s"),
        (dict(controller="pid", parameters={"kp": -1}, reference_json=step, duration_s=7,
              model_json=m), 422, "kp"),
        (dict(controller="pid", reference_json=step, duration_s=7, model_json={"irc": {}}), 422, "model"),
    ]
    for kwargs, code, match in cases:
        with pytest.raises(StationRefused, match=match) as info:
            rig.cmd("start_tracking", trial_id=1, **kwargs)
        assert info.value.code == code, kwargs


def test_reference_limit_follows_the_ceiling():
    rig, _ = with_tolerance(40.0)                    # f(40) of the paper IRC is about 3.5 N
    with pytest.raises(StationRefused, match="under the present ceiling"):
        rig.cmd("start_tracking", trial_id=1, controller="pid",
                reference_json={"kind": "step", "amplitude": 10}, duration_s=7, model_json=_paper_model())


def test_one_procedure_at_a_time_and_the_checklist_on_real_devices():
    rig, _ = with_tolerance(90.0)
    rig.cmd("start_tracking", trial_id="a", controller="pid",
            reference_json={"kind": "step", "amplitude": 10}, duration_s=7, model_json=_paper_model())
    with pytest.raises(StationRefused, match="already running") as info:
        rig.cmd("start_identification", trial_id="b")
    assert info.value.code == 409
    real = Rig(is_virtual=False)
    real.open(device="serial")
    with pytest.raises(StationRefused, match="checklist") as info:
        real.cmd("start_max_voltage_test", trial_id=1)
    assert info.value.code == 409
    real.cmd("confirm_checklist")
    real.cmd("start_max_voltage_test", trial_id=1)


def test_tracking_runs_its_duration_and_reports_metrics():
    rig, muscle = with_tolerance(90.0)
    rig.cmd("start_tracking", trial_id="t", controller="pid",
            reference_json={"kind": "step", "amplitude": 10}, duration_s=3, model_json=_paper_model())
    muscle.tick(SETTLE + 301 + 150)
    end = finished(rig, "t")
    r = end["result"]
    assert end["kind"] == "procedure_finished" and r["samples"] == 301
    assert set(r["metrics"]) >= {"max", "mean", "mode", "std", "rmse", "window_s"}
    assert r["metrics"]["window_s"] == [2.0, 3.0]
    recs = [s for s in rig.sink.samples if s["trial_id"] == "t" and s["reference_n"] is not None]
    assert len(recs) == 301 and recs[0]["reference_n"] == 10.0
    assert all(s["stimulation"] <= 90.0 for s in recs)


def test_stop_and_participant_stop_abort_with_a_ramp():
    for command, reason in (("stop", "Stopped by the clinician"), ("participant_stop", "participant asked")):
        rig, muscle = with_tolerance(90.0)
        rig.cmd("start_tracking", trial_id="t", controller="pid",
                reference_json={"kind": "step", "amplitude": 10}, duration_s=7, model_json=_paper_model())
        muscle.tick(SETTLE + 100)
        level = rig.stim.output
        assert level > 0
        rig.cmd(command)
        outs = [muscle.tick()["stimulation"] for _ in range(110)]
        assert all(b <= a for a, b in zip(outs, outs[1:], strict=False)) and outs[-1] == 0.0
        end = finished(rig, "t")
        assert end["kind"] == "procedure_aborted" and reason in end["reason"]
        assert end["result"]["complete"] is False and end["result"]["samples"] >= 100
