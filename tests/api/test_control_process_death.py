"""The control process dies: the station is reported faulted, its trial is aborted with its samples, the
next command restarts it (refused with a sentence), and a session can be opened again."""

from __future__ import annotations

import os
import signal
import time

import pytest

from .conftest import make_api, wait_trial

pytestmark = pytest.mark.slow


def spawned_station(settings, sinks):
    from fesdash.api.app import default_station_factory

    return default_station_factory(settings, sinks)


@pytest.fixture()
def spawned_api(tmp_path, monkeypatch):
    yield from make_api(tmp_path, monkeypatch, station_factory=spawned_station)


def test_killed_control_process_faults_the_station_and_is_restarted(spawned_api):
    api = spawned_api
    api.make_user("ann")
    c = api.bearer("ann")
    pid = c.post("/api/participants", json={"code": "D1"}).json()["id"]
    sid = c.post("/api/sessions", json={"participant_id": pid}).json()["id"]
    tid = c.post(f"/api/sessions/{sid}/max-voltage-test",
                 json={"start": 10, "step": 5, "step_duration_s": 60}).json()["trial_id"]
    deadline = time.monotonic() + 30
    while c.get(f"/api/trials/{tid}").json()["sample_count"] < 50 and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(api.ctx.station.pid, signal.SIGKILL)
    trial = wait_trial(c, tid, timeout_s=30)
    assert trial["status"] == "aborted" and "control process" in trial["reason"]
    assert trial["sample_count"] >= 50
    runtime = c.get("/api/runtime").json()
    assert runtime["state"] == "fault" and "control process" in runtime["station"]["fault_reason"]
    from fastapi.testclient import TestClient

    r = TestClient(api.app).post("/api/estop")  # honest: the stop cannot be passed on
    assert r.status_code == 503 and "emergency switch" in r.json()["detail"]
    r = c.post(f"/api/sessions/{sid}/max-voltage-test", json={})
    assert r.status_code == 409 and "restarted" in r.json()["detail"]
    assert c.get(f"/api/sessions/{sid}").json()["status"] == "closed"
    r = c.post("/api/sessions", json={"participant_id": pid})
    assert r.status_code == 201 and r.json()["active"]
    assert c.get("/api/runtime").json()["state"] == "idle"
    assert TestClient(api.app).post("/api/estop").status_code == 200  # the new process takes it
