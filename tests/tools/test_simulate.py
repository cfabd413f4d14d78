from __future__ import annotations

import json

import pytest

from fesdash.cli import main

PAPER_PID = json.dumps({"kp": 14.0, "ki": 18.0, "kd": 2.0})


def _run_json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_simulate_json_shape_and_protocol_window(capsys):
    out = _run_json(capsys, ["simulate", "--participant", "paper", "--controller", "pid", "--reference",
                             "step:10", "--parameters", PAPER_PID, "--json"])
    assert set(out) == {"participant", "controller", "reference", "duration_s", "metrics"}
    assert out["controller"]["name"] == "pid" and out["controller"]["parameters"]["kp"] == 14.0
    assert out["reference"] == {"kind": "step", "amplitude": 10.0}
    assert out["duration_s"] == 7.0 and out["metrics"]["window_s"] == [2.0, 7.0]
    assert out["participant"]["tolerated_max"] == 90 and out["participant"]["seed"] == 0
    assert 0.0 < out["metrics"]["mean"] < 1.0


def test_simulate_sine_is_two_periods_and_seed_changes_the_noise(capsys):
    argv = ["simulate", "--participant", "paper", "--controller", "hybrid-adrc", "--reference", "sine:15:8",
            "--parameters", "{}", "--json"]
    a = _run_json(capsys, argv + ["--seed", "1"])
    b = _run_json(capsys, argv + ["--seed", "2"])
    assert a["duration_s"] == 16.0 and a["metrics"]["window_s"] == [2.0, 16.0]
    assert a["metrics"]["mean"] != b["metrics"]["mean"]
    assert a["metrics"]["mean"] < 0.6


def test_simulate_csv_reference_and_plot(tmp_path, capsys):
    csv_path = tmp_path / "ref.csv"
    csv_path.write_text("# a ramp and hold\nt_s,force_n\n0,0\n3,9\n8,9\n")
    html = tmp_path / "out.html"
    out = _run_json(capsys, ["simulate", "--participant", "paper", "--controller", "ladrc", "--reference",
                             str(csv_path), "--parameters", "{}", "--json", "--plot", str(html)])
    assert out["reference"]["kind"] == "csv" and out["reference"]["force_n"] == [0.0, 9.0, 9.0]
    assert out["duration_s"] == 8.0
    text = html.read_text()
    assert "plotly" in text.lower() and "observer z1" in text and "stimulation" in text


def test_simulate_bad_input_names_the_field(capsys):
    assert main(["simulate", "--participant", "paper", "--controller", "pid", "--reference", "sine:15"]) == 2
    assert "reference" in capsys.readouterr().err
    assert main(["simulate", "--participant", "paper", "--controller", "pid", "--reference", "step:10",
                 "--parameters", '{"kq": 1}']) == 2
    assert "kq" in capsys.readouterr().err
    assert main(["simulate", "--participant", "nobody", "--controller", "pid", "--reference", "step:10"]) == 2
    assert "participant" in capsys.readouterr().err
    for bad in ("-1", "nan", "inf"):
        assert main(["simulate", "--participant", "paper", "--controller", "pid", "--reference", "step:10",
                     "--parameters", "{}", "--slew-per-s", bad]) == 2
        assert "--slew-per-s" in capsys.readouterr().err


def test_simulate_json_reports_the_smoothness_of_the_stimulation_after_the_gate(capsys):
    """The metrics carry the four smoothness figures; they are those of the stimulation the gate let
    through on the window, in % of the ceiling, computed here with numpy from the same trial."""
    import numpy as np

    from fesdash.devices.participants import load_participant
    from fesdash.science.closed_loop import simulate_trial
    from fesdash.science.controllers import make_controller
    from fesdash.science.references import StepReference

    out = _run_json(capsys, ["simulate", "--participant", "paper", "--controller", "pid", "--reference",
                             "step:10", "--parameters", PAPER_PID, "--json"])
    m = out["metrics"]
    spec = load_participant("paper").replace(seed=0)
    run = simulate_trial(make_controller("pid", 0.01, json.loads(PAPER_PID)), StepReference(10.0), spec,
                         7.0, 0.01, 100, ceiling=90.0, slew_per_s=400.0)
    s = run.stimulation[run.t_s >= 2.0 - 1e-9]
    assert m["stimulation_std_percent"] == pytest.approx(100 * np.std(s, ddof=1) / 90.0, abs=1e-5)
    assert m["stimulation_activity_percent"] == pytest.approx(
        100 * np.sqrt(np.mean(np.diff(s) ** 2)) / 90.0, abs=1e-5)
    assert m["stimulation_at_zero_fraction"] == pytest.approx(np.mean(s == 0.0), abs=1e-6)
    assert m["stimulation_at_ceiling_fraction"] == pytest.approx(np.mean(s >= 0.99 * 90.0), abs=1e-6)
    assert 0.0 < m["stimulation_std_percent"] < 100.0
