"""A whole session over REST with a bearer token, on the paper's virtual participant at speed 0:
participant -> session -> max-voltage test -> mark tolerance -> identification -> tracking with
``hybrid-adrc`` and ``pid`` -> statistics -> CSV with one row per tick of the trial."""

from __future__ import annotations

import csv
import io
import math
import time

import pytest

from .conftest import wait_trial

pytestmark = pytest.mark.slow


def _wait_procedure_time(client, at_least_s: float, timeout_s: float = 60.0) -> float:
    """Poll ``GET /api/runtime`` until the running procedure's own time passes ``at_least_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        proc = client.get("/api/runtime").json()["station"].get("procedure") or {}
        if proc.get("t_s", 0.0) >= at_least_s:
            return proc["t_s"]
        time.sleep(0.02)  # waits for the loop thread (virtual time), bounded
    raise AssertionError("the procedure did not advance")


def test_whole_session_over_rest_with_a_bearer_token(station_api):
    station_api.make_user("script", "clinician")
    c = station_api.bearer("script")
    assert "Authorization" in c.headers and not c.cookies
    pid = c.post("/api/participants", json={"code": "PAPER-1"}).json()["id"]
    r = c.post("/api/sessions", json={"participant_id": pid, "device": "virtual",
                                      "virtual_participant": "paper"})
    assert r.status_code == 201
    sid = r.json()["id"]

    # Max-voltage test: a staircase 50, 60, 70, ... % held 60 s each; tolerance marked in the 4th level.
    r = c.post(f"/api/sessions/{sid}/max-voltage-test", json={"start": 50, "step": 10, "step_duration_s": 60})
    assert r.status_code == 202
    mvt = r.json()["trial_id"]
    _wait_procedure_time(c, 185.0)
    r = c.post(f"/api/sessions/{sid}/max-voltage-test/tolerance")
    assert r.status_code == 202 and r.json()["trial_id"] == mvt
    mvt_trial = wait_trial(c, mvt)
    assert mvt_trial["status"] == "completed" and mvt_trial["result"]["ended_by"] == "tolerance_marked"
    tolerated = mvt_trial["result"]["tolerated_max"]
    assert 70 <= tolerated <= 90
    assert c.get(f"/api/sessions/{sid}").json()["tolerated_max"] == tolerated

    # Identification: the experiment on the station, the fit in the worker pool.
    r = c.post(f"/api/sessions/{sid}/identification", json={"mode": "full"})
    assert r.status_code == 202
    ident = wait_trial(c, r.json()["trial_id"], timeout_s=120)
    assert ident["status"] == "completed", ident
    ident_json = ident["result"]["identification"]
    assert set(ident_json) >= {"tau", "tau_paper_rule", "irc", "lad"}
    assert 0.0 < ident_json["tau"] < 0.3  # the paper participant's tau is 0.1 s
    models = c.get(f"/api/participants/{pid}/models").json()
    assert [m["version"] for m in models] == [1] and models[0]["trial_id"] == ident["id"]
    session = c.get(f"/api/sessions/{sid}").json()
    assert session["model_id"] == models[0]["id"] and session["model"] == ident["model"]
    assert "u" not in ident["result"]  # the raw experiment is in the samples, not copied into the record

    results = {}
    for controller in ("hybrid-adrc", "pid"):
        body = {"controller": controller, "reference": {"kind": "step", "amplitude": 10}, "duration_s": 7}
        r = c.post(f"/api/sessions/{sid}/tracking", json=body)
        assert r.status_code == 202, r.text
        trial = wait_trial(c, r.json()["trial_id"], timeout_s=120)
        assert trial["status"] == "completed", trial
        assert trial["parameters"]["controller"] == controller and trial["parameters"]["reference"] == {
            "kind": "step", "amplitude": 10.0}
        assert trial["model"] == ident["model"]
        m = trial["metrics"]
        assert set(m) >= {"max", "mean", "mode", "std", "rmse", "overshoot", "rise_time_s", "settling_time_s",
                          "window_s"}
        results[controller] = trial

        # CSV: comment header, then one row per control tick of the trial, contiguous, 10 ms apart.
        text = c.get(f"/api/trials/{trial['id']}/samples?format=csv").text
        comments = [line for line in text.splitlines() if line.startswith("#")]
        assert any("participant_code: PAPER-1" in line for line in comments)
        assert any(line.startswith("# model:") and '"tau"' in line for line in comments)
        assert any(line.startswith("# units:") for line in comments)
        body_lines = [x for x in text.splitlines() if not x.startswith("#")]
        rows = list(csv.DictReader(io.StringIO("\n".join(body_lines))))
        assert len(rows) == trial["sample_count"] >= 700
        seqs = [int(row["seq"]) for row in rows]
        assert seqs == list(range(seqs[0], seqs[0] + len(rows)))
        ts = [float(row["t_s"]) for row in rows]
        assert all(math.isclose(b - a, 0.01, abs_tol=1e-9) for a, b in zip(ts, ts[1:], strict=False))
        assert {"reference_n", "force_n", "force_x_n", "force_y_n", "force_z_n", "command", "stimulation",
                "z1", "z2", "z3", "flags"} <= set(rows[0])
        assert max(float(row["stimulation"]) for row in rows) <= tolerated + 1e-9  # the gate's ceiling
        # The tracking ticks are the rows with a reference (before: settling at rest; after: ramp-down):
        # round(duration / h) + 1 of them, and the stored RMSE is the RMSE of their error on the window.
        tracked = [row for row in rows if row["reference_n"]]
        assert len(tracked) == 701
        t0 = float(tracked[0]["t_s"])
        start, end = m["window_s"]
        errors = [float(row["reference_n"]) - float(row["force_n"]) for row in tracked
                  if start - 1e-6 <= float(row["t_s"]) - t0 <= end + 1e-6]
        assert m["rmse"] == pytest.approx(math.sqrt(sum(e * e for e in errors) / len(errors)), rel=1e-3)
    # Both controllers track the 10 N step on the identified model (the science issues' figures are
    # checked there; here: a sane trial, not a diverged one).
    for trial in results.values():
        assert trial["metrics"]["rmse"] < 2.0
    # The design tools on the session's model give the very parameters the trials ran with.
    r = c.post("/api/tune", json={"session_id": sid, "controller": "pid"})
    assert r.status_code == 200 and r.json()["parameters"] == results["pid"]["parameters"]["parameters"]
    r = c.post("/api/simulate", json={"session_id": sid, "controller": "hybrid-adrc",
                                      "reference": {"kind": "step", "amplitude": 10}, "duration_s": 7})
    assert r.status_code == 200
    preview = r.json()
    assert preview["controller"]["parameters"] == results["hybrid-adrc"]["parameters"]["parameters"]
    assert len(preview["force_n"]) == 701 and preview["metrics"]["rmse"] < 2.0
    for name, trial in results.items():
        print(name, trial["metrics"], "tolerated", tolerated, "tau", ident_json["tau"])
    listed = c.get("/api/trials", params={"session_id": sid, "kind": "tracking"}).json()
    assert listed["total"] == 2
