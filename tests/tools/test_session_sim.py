from __future__ import annotations

import json

import numpy as np
import pytest

from fesdash.cli import main
from fesdash.devices.participants import load_participant, preset_json
from fesdash.science.controllers import PRESETS
from fesdash.tools.session_sim import run_session

FIXED = {"hybrid-adrc": dict(PRESETS["hybrid-adrc"]), "pid": {"kp": 14.0, "ki": 18.0, "kd": 2.0}}


def test_session_report_has_the_exact_shape_of_design_md():
    raw = preset_json("paper")
    out = run_session(load_participant("paper"), 0, participant_json=raw, parameters=FIXED)
    report = out.report
    assert set(report) == {"participant", "max_voltage_test", "identification", "trials", "skipped"}
    assert report["participant"] == {**raw, "seed": 0}
    assert report["max_voltage_test"] == {"tolerated_max": 90.0}     # the staircase stops above 90
    ident = report["identification"]
    assert {"tau", "tau_paper_rule", "irc", "lad"} <= set(ident)
    assert {"kind", "order", "coefficients", "t_min", "t_max", "f_max", "fit_table"} <= set(ident["irc"])
    assert {"b0", "a1", "a0", "fit_percent"} <= set(ident["lad"])
    assert abs(ident["tau"] - 0.1) < 0.05                              # the model-based estimate
    trials = report["trials"]
    assert len(trials) == 12 and report["skipped"] == []
    for t in trials:
        assert set(t) == {"controller", "parameters", "reference", "duration_s", "metrics"}
        kind = t["reference"]["kind"]
        assert t["duration_s"] == (7.0 if kind == "step" else 16.0)
        assert t["metrics"]["window_s"] == ([2.0, 7.0] if kind == "step" else [2.0, 16.0])
    # the smoothness of the stimulation after the gate, on the window, in % of the session's ceiling
    for t, run in zip(trials, out.runs, strict=True):
        m, s = t["metrics"], run.stimulation[run.t_s >= 2.0 - 1e-9]
        assert run.ceiling == 90.0
        assert m["stimulation_std_percent"] == pytest.approx(100 * np.std(s, ddof=1) / 90.0, abs=1e-5)
        assert m["stimulation_activity_percent"] == pytest.approx(
            100 * np.sqrt(np.mean(np.diff(s) ** 2)) / 90.0, abs=1e-5)
        assert m["stimulation_at_zero_fraction"] == pytest.approx(np.mean(s <= 0.0), abs=1e-6)
        assert m["stimulation_at_ceiling_fraction"] == pytest.approx(np.mean(s >= 89.1), abs=1e-6)
    assert [t["controller"] for t in trials[:2]] == ["hybrid-adrc", "pid"]
    assert {t["reference"]["amplitude"] for t in trials} == {10, 15, 20}
    # the controllers were reset with the identified model, not the truth
    assert out.model.tau_s == pytest.approx(ident["tau"])
    json.dumps(report)                                                 # serialisable as it is


def test_references_above_the_identified_f_max_are_skipped_with_a_reason():
    out = run_session(load_participant("weaker"), 0, parameters=FIXED)      # f_max about 15.9 N
    skipped = out.report["skipped"]
    assert {s["reference"]["amplitude"] for s in skipped} >= {20}
    assert all("f_max" in s["reason"] for s in skipped)
    assert all(t["reference"]["amplitude"] < 15.9 for t in out.report["trials"])


@pytest.mark.slow
def test_session_sim_cli_designs_from_the_identification_and_meets_the_accuracy_targets(capsys):
    assert main(["session-sim", "--participant", "paper", "--seed", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    by = {(t["controller"], t["reference"]["kind"], t["reference"]["amplitude"]): t for t in report["trials"]}
    step, sine = by[("hybrid-adrc", "step", 10)]["metrics"], by[("hybrid-adrc", "sine", 15)]["metrics"]
    assert step["mean"] <= 0.15 and step["max"] <= 0.8
    assert sine["mean"] <= 0.5
    assert by[("hybrid-adrc", "step", 10)]["parameters"] != PRESETS["hybrid-adrc"]   # designed, not preset


def test_trials_go_through_the_stations_slew_limit_unless_it_is_turned_off():
    """session-sim runs every trial through the gate's default slew limit on rises (the virtual
    stimulator's 0-100 % in 0.25 s: 4 % per 10 ms tick); with the limit off, the controllers' own first
    rise is far steeper."""
    import numpy as np

    from fesdash.science.references import PAPER_PROTOCOL
    from fesdash.tools.session_sim import STATION_SLEW_PER_S

    assert STATION_SLEW_PER_S == 400.0
    protocol = PAPER_PROTOCOL[:1]
    gated = run_session(load_participant("paper"), 0, parameters=FIXED, protocol=protocol)
    free = run_session(load_participant("paper"), 0, parameters=FIXED, protocol=protocol, slew_per_s=None)
    for run in gated.runs:
        assert np.diff(run.stimulation).max() <= 4.0 + 1e-9
    assert max(np.diff(run.stimulation).max() for run in free.runs) > 10.0
    assert main(["session-sim", "--participant", "paper", "--slew-per-s", "-5"]) == 2
