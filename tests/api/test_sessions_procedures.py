"""Sessions and procedures over REST against the real control loop (in a thread, speed 0)."""

from __future__ import annotations

import pytest

from .conftest import audit_actions, wait_trial


@pytest.fixture()
def client(station_api):
    station_api.make_user("ann")
    return station_api.bearer("ann")


@pytest.fixture()
def session_id(client):
    pid = client.post("/api/participants", json={"code": "P1"}).json()["id"]
    r = client.post("/api/sessions", json={"participant_id": pid, "device": "virtual",
                                          "virtual_participant": "paper"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_open_session_validates_and_reports_active(client, session_id):
    s = client.get(f"/api/sessions/{session_id}").json()
    assert s["active"] and s["status"] == "open" and s["virtual_participant"]["tau"] == 0.1
    pid = s["participant_id"]
    r = client.post("/api/sessions", json={"participant_id": pid, "device": "serial"})
    assert r.status_code == 409 and "serial" in r.json()["detail"]
    r = client.post("/api/sessions", json={"participant_id": pid, "virtual_participant": "nobody"})
    assert r.status_code == 422 and "virtual_participant" in r.json()["detail"]
    r = client.post("/api/sessions", json={"participant_id": pid, "virtual_participant": "/etc/passwd"})
    assert r.status_code == 422  # a path on the server is never read
    bad = {**s["virtual_participant"], "tau": -1}
    r = client.post("/api/sessions", json={"participant_id": pid, "virtual_participant": bad})
    assert r.status_code == 422 and "tau" in r.json()["detail"]
    assert client.post("/api/sessions", json={"participant_id": 999}).status_code == 404
    assert client.get("/api/sessions/999").status_code == 404
    page = client.get("/api/sessions", params={"participant_id": pid, "status": "open"}).json()
    assert page["total"] == 1 and page["items"][0]["id"] == session_id
    # A second session replaces the first on the station; the first is closed.
    r = client.post("/api/sessions", json={"participant_id": pid, "virtual_participant": "weaker"})
    assert r.status_code == 201 and r.json()["active"]
    assert client.get(f"/api/sessions/{session_id}").json()["status"] == "closed"
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test", json={})
    assert r.status_code == 409 and "closed" in r.json()["detail"]


def test_checklist_tare_limits_close(station_api, client, session_id):
    r = client.post(f"/api/sessions/{session_id}/checklist", json={"confirmed": False})
    assert r.status_code == 422 and "confirmed" in r.json()["detail"]
    r = client.post(f"/api/sessions/{session_id}/checklist",
                    json={"confirmed": True, "items": {"consent": True, "contraindications": False}})
    assert r.status_code == 422 and "contraindications" in r.json()["detail"]
    items = {"contraindications": True, "consent": True, "electrode_placement": True}
    r = client.post(f"/api/sessions/{session_id}/checklist", json={"confirmed": True, "items": items})
    assert r.status_code == 200 and r.json()["checklist_confirmed_at"] is not None
    assert station_api.ctx.station.status()["checklist_confirmed"]
    assert client.post(f"/api/sessions/{session_id}/tare").status_code == 200
    r = client.post(f"/api/sessions/{session_id}/limits", json={"clinician_cap": 40, "force_cap_n": 25})
    # What the session shows is what the gate applies, the untouched limits included.
    assert r.status_code == 200 and r.json()["limits"] == {"clinician_cap": 40, "force_cap_n": 25,
                                                           "max_stimulation_s": 1800.0,
                                                           "electrode_area_cm2": None}
    limits = station_api.ctx.station.refresh_status()["limits"]
    assert limits["clinician_cap"] == 40 and limits["force_cap_n"] == 25
    r = client.post(f"/api/sessions/{session_id}/limits", json={"force_cap_n": -1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "force_cap_n"
    # The clinician's cap bounds the max-voltage test's ceiling (the station refuses above it).
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test", json={"ceiling": 60})
    assert r.status_code == 422 and "ceiling" in r.json()["detail"]
    # The refused start is kept, as refused, with the station's sentence (ids are never reused).
    refused = client.get("/api/trials", params={"session_id": session_id}).json()["items"]
    assert [t["status"] for t in refused] == ["refused"] and "ceiling" in refused[0]["reason"]
    r = client.post(f"/api/sessions/{session_id}/close")
    assert r.status_code == 200 and r.json()["status"] == "closed" and not r.json()["active"]
    assert client.post(f"/api/sessions/{session_id}/tare").status_code == 409
    actions = set(audit_actions(station_api))
    assert {"checklist_confirmed", "limits_changed", "session_opened", "session_closed"} <= actions


def test_max_voltage_test_to_tolerated_maximum(station_api, client, session_id):
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test",
                    json={"start": 20, "step": 10, "step_duration_s": 0.5})
    assert r.status_code == 202
    trial_id = r.json()["trial_id"]
    trial = wait_trial(client, trial_id)
    assert trial["status"] == "completed" and trial["kind"] == "max_voltage_test"
    assert trial["parameters"] == {"start": 20, "step": 10, "step_duration_s": 0.5}
    tolerated = trial["result"]["tolerated_max"]
    assert tolerated is not None and tolerated <= 90  # the paper participant asks to stop above 90 %
    assert client.get(f"/api/sessions/{session_id}").json()["tolerated_max"] == tolerated
    # Every tick of the trial is stored, in order, and the stimulation never exceeded the test's ceiling.
    samples = client.get(f"/api/trials/{trial_id}/samples?format=json").json()["samples"]
    assert len(samples["seq"]) == trial["sample_count"] > 100
    assert samples["seq"] == list(range(samples["seq"][0], samples["seq"][0] + len(samples["seq"])))
    assert max(samples["stimulation"]) <= 100
    kinds = [e["kind"] for e in trial["events"]]
    assert "procedure_started" in kinds and "procedure_finished" in kinds
    audit = set(audit_actions(station_api))
    assert {"stimulation_started", "stimulation_finished", "procedure_requested"} <= audit


def test_tolerance_mark_stop_participant_stop_and_one_procedure_at_a_time(station_api, client, session_id):
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test/tolerance")
    assert r.status_code == 409 and "not running" in r.json()["detail"]
    # A slow staircase so that the test is still running when the next requests arrive.
    tid = client.post(f"/api/sessions/{session_id}/max-voltage-test",
                      json={"start": 10, "step": 5, "step_duration_s": 60}).json()["trial_id"]
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test", json={})
    assert r.status_code == 409 and "one procedure at a time" in r.json()["detail"]
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test/tolerance")
    assert r.status_code == 202 and r.json()["trial_id"] == tid
    trial = wait_trial(client, tid)
    assert trial["status"] == "completed" and trial["result"]["ended_by"] == "tolerance_marked"
    # Stop: the trial is aborted, its samples kept.
    tid = client.post(f"/api/sessions/{session_id}/max-voltage-test",
                      json={"start": 10, "step": 5, "step_duration_s": 60}).json()["trial_id"]
    r = client.post(f"/api/sessions/{session_id}/stop")
    assert r.status_code == 202 and r.json()["trial_id"] == tid
    trial = wait_trial(client, tid)
    assert trial["status"] == "aborted" and "clinician" in trial["reason"] and trial["sample_count"] > 0
    # The participant's stop, in the max-voltage test, also marks the tolerance.
    tid = client.post(f"/api/sessions/{session_id}/max-voltage-test",
                      json={"start": 10, "step": 5, "step_duration_s": 60}).json()["trial_id"]
    r = client.post(f"/api/sessions/{session_id}/participant-stop")
    assert r.status_code == 202 and r.json()["trial_id"] == tid
    trial = wait_trial(client, tid)
    assert trial["status"] == "completed" and trial["result"]["ended_by"] == "participant_stop"


def test_estop_needs_no_credentials_latches_and_release_needs_a_user(station_api, client, session_id):
    from fastapi.testclient import TestClient

    tid = client.post(f"/api/sessions/{session_id}/max-voltage-test",
                      json={"start": 10, "step": 5, "step_duration_s": 60}).json()["trial_id"]
    anonymous = TestClient(station_api.app)
    r = anonymous.post("/api/estop")
    assert r.status_code == 200 and r.json()["state"] == "estop"
    trial = wait_trial(client, tid)
    assert trial["status"] == "aborted" and "Emergency stop" in trial["reason"]
    assert station_api.ctx.station.refresh_status()["state"] == "estop"
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test", json={})
    assert r.status_code == 409 and "emergency stop" in r.json()["detail"].lower()
    assert anonymous.post("/api/estop/release").status_code == 401
    r = client.post("/api/estop/release")
    assert r.status_code == 200
    assert station_api.ctx.station.refresh_status()["state"] == "idle"
    r = client.post(f"/api/sessions/{session_id}/max-voltage-test", json={"start": 10, "step": 40,
                                                                         "step_duration_s": 0.2})
    assert r.status_code == 202
    wait_trial(client, r.json()["trial_id"])
    # The e-stop's audit rows are rate-limited; the stop itself never is.
    for _ in range(5):
        assert anonymous.post("/api/estop", json={"source": "pedal"}).status_code == 200
    from fesdash.store.models import AuditEvent

    with station_api.ctx.session_factory() as db:
        rows = db.query(AuditEvent).filter(AuditEvent.action == "estop_requested").all()
    assert 2 <= len(rows) <= 3


def test_identification_and_tracking_need_their_preconditions(client, session_id):
    r = client.post(f"/api/sessions/{session_id}/identification", json={"mode": "irc"})
    assert r.status_code == 409 and "earlier model" in r.json()["detail"]
    r = client.post(f"/api/sessions/{session_id}/identification", json={"mode": "quick"})
    assert r.status_code == 422
    body = {"controller": "hybrid-adrc", "reference": {"kind": "step", "amplitude": 10}, "duration_s": 7}
    r = client.post(f"/api/sessions/{session_id}/tracking", json=body)
    assert r.status_code == 409 and "identified model" in r.json()["detail"]
    r = client.post(f"/api/sessions/{session_id}/tracking", json={**body, "controller": "bang-bang"})
    assert r.status_code == 422 and "controller" in r.json()["detail"]
    r = client.post(f"/api/sessions/{session_id}/tracking", json={**body, "reference": {"kind": "step"}})
    assert r.status_code == 422 and "amplitude" in r.json()["detail"]
    r = client.post(f"/api/sessions/{session_id}/tracking", json={**body, "duration_s": 0})
    assert r.status_code == 422


def test_design_tools_need_the_sessions_model(client, session_id):
    r = client.post("/api/tune", json={"session_id": session_id, "controller": "pid"})
    assert r.status_code == 409 and "no identified model" in r.json()["detail"]
    r = client.post("/api/simulate", json={"session_id": session_id, "controller": "pid",
                                           "reference": {"kind": "step", "amplitude": 5}})
    assert r.status_code == 409
    r = client.post("/api/simulate", json={"session_id": 424242, "controller": "pid",
                                           "reference": {"kind": "step", "amplitude": 5}})
    assert r.status_code == 404


def test_the_design_tools_go_through_the_open_sessions_slew_limit(client, session_id):
    """The tuning preview shows what will reach the participant: the gate's slew limit on rises (the
    full range in 0.25 s on the virtual 0-100 % stimulator: 4 % per 10 ms tick), not the raw command."""
    import numpy as np

    slew = client.get("/api/runtime").json()["station"]["limits"]["slew_per_s"]
    assert slew == pytest.approx(400.0)
    model = client.get(f"/api/sessions/{session_id}").json()["virtual_participant"]
    body = {"model": {k: model[k] for k in ("irc", "lad", "tau")},
            "controller": {"name": "hybrid-adrc-paper", "parameters": {}},
            "reference": {"kind": "step", "amplitude": 10}, "duration_s": 3}
    out = client.post("/api/simulate", json=body).json()
    stim = np.array(out["stimulation"])
    rises = np.diff(stim)
    assert rises.max() <= slew * out["period_s"] + 1e-9
    assert np.any(np.isclose(rises, 4.0))              # the limit was reached, so it was in force
    assert (np.array(out["command"])[1:] - stim[:-1]).max() > 4.0   # and the controller asked for more
