"""Issue 11's guarantees at the web side of the seam: any ``POST /api/estop`` stops, whatever its body,
without the thread pool; bodies are bounded while they stream in; ``fesdash estop`` reaches the control
process directly; a refused or unanswered start is never lost; limits belong to the session; a fault is
cleared without an e-stop (docs/safety.md)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time

import anyio
import httpx
import pytest

from fesdash.api.routes.estop import AuditLimiter, annotation
from fesdash.runtime.events import StationRefused
from tests.api.conftest import audit_actions, wait_trial
from tests.api.test_kill_recovery import _serve
from tests.conftest import free_port

MALFORMED = [
    ({"json": {"source": None}}, "source null"),
    ({"json": {"source": 5}}, "source a number"),
    ({"json": {"source": "x" * 10_000}}, "a long source"),
    ({"content": b"{not json", "headers": {"Content-Type": "application/json"}}, "invalid JSON"),
    ({"json": []}, "a list"),
    ({"content": b"stop!", "headers": {"Content-Type": "text/plain"}}, "text/plain"),
    ({}, "no body"),
]


@pytest.fixture()
def client(station_api):
    station_api.make_user("clin")
    return station_api.login("clin")


@pytest.mark.parametrize(("kwargs", "what"), MALFORMED, ids=[m[1] for m in MALFORMED])
def test_any_estop_body_stops_the_station(station_api, client, kwargs, what):
    r = client.post("/api/sessions", json={"participant_id": client.post(
        "/api/participants", json={"code": "P-1"}).json()["id"], "device": "virtual"})
    assert r.status_code == 201, r.text
    anonymous = station_api.client
    answer = anonymous.post("/api/estop", **kwargs)
    assert answer.status_code == 200, (what, answer.text)
    assert answer.json()["state"] == "estop"
    assert station_api.ctx.station.refresh_status()["state"] == "estop", what


def test_the_estop_needs_no_thread_of_the_pool(station_api, client):
    """Every worker thread of the pool busy (as 240 log-ins hashing passwords make it): the e-stop still
    answers, and latches; any route that needs the pool waits."""
    portal = station_api.client.portal
    limiter = portal.call(anyio.to_thread.current_default_thread_limiter)
    total = limiter.total_tokens
    release = threading.Event()
    portal.call(setattr, limiter, "total_tokens", 1)
    blocked = portal.start_task_soon(anyio.to_thread.run_sync, release.wait)
    try:
        time.sleep(0.2)
        answers: list[httpx.Response] = []
        t = threading.Thread(target=lambda: answers.append(station_api.client.post("/api/estop", json={})))
        t.start()
        t.join(10)
        assert answers and answers[0].status_code == 200, "the e-stop waited for the thread pool"
        # (The station's state is read after the pool is free again: that read needs it.)
    finally:
        release.set()
        blocked.result(5)
        portal.call(setattr, limiter, "total_tokens", total)
    assert station_api.ctx.station.refresh_status()["state"] == "estop"


def test_estop_audit_is_rate_limited_per_source_with_a_bounded_memory():
    limiter = AuditLimiter(interval_s=1.0, memory=3)
    assert limiter.due(("button", "1.2.3.4"), now=0.0)
    assert not limiter.due(("button", "1.2.3.4"), now=0.5)
    assert limiter.due(("key", "1.2.3.4"), now=0.5)        # another source is audited
    assert limiter.due(("button", "1.2.3.4"), now=1.5)
    for i in range(100):
        limiter.due((f"source-{i}", "ip"), now=2.0)
    assert len(limiter) == 3
    assert annotation(b'{"source": 5}', True) == "api"
    assert annotation(b'{"source": "' + b"y" * 500 + b'"}', True) == "y" * 64
    assert annotation(b"[]", True) == "api" and "unreadable" in annotation(b"{x", True)


def test_a_refused_start_is_kept_as_refused_and_an_unanswered_one_is_settled_by_the_station(
        station_api, client, monkeypatch):
    pid = client.post("/api/participants", json={"code": "P-2"}).json()["id"]
    sid = client.post("/api/sessions", json={"participant_id": pid, "device": "virtual"}).json()["id"]
    station = station_api.ctx.station

    def no_answer(*args, **kwargs):
        raise StationRefused("The control process did not answer in time.", 504)

    monkeypatch.setattr(station, "start_max_voltage_test", no_answer)
    r = client.post(f"/api/sessions/{sid}/max-voltage-test", json={})
    assert r.status_code == 504
    trials = client.get("/api/trials", params={"session_id": sid}).json()["items"]
    assert [t["status"] for t in trials] == ["running"]        # the station may be running it: kept
    trial_id = trials[0]["id"]
    # The station's own word settles it: here, that the command came after its deadline.
    station_api.ctx.recorder.on_event({"kind": "procedure_refused", "session_id": sid, "trial_id": trial_id,
                                       "t_s": 0.0, "reason": "received after its deadline", "code": 504})
    settled = wait_trial(client, trial_id, timeout_s=10)
    assert settled["status"] == "refused" and "deadline" in settled["reason"]
    assert "stimulation_refused" in audit_actions(station_api)
    monkeypatch.undo()
    again = client.post(f"/api/sessions/{sid}/max-voltage-test", json={}).json()["trial_id"]
    assert again > trial_id


def test_limits_of_one_participants_session_never_reach_the_next(station_api, client):
    a = client.post("/api/participants", json={"code": "P-A"}).json()["id"]
    b = client.post("/api/participants", json={"code": "P-B"}).json()["id"]
    sa = client.post("/api/sessions", json={"participant_id": a, "device": "virtual"}).json()["id"]
    r = client.post(f"/api/sessions/{sa}/limits", json={"clinician_cap": 15, "max_stimulation_s": 60})
    assert r.status_code == 200 and r.json()["limits"]["clinician_cap"] == 15
    sb = client.post("/api/sessions", json={"participant_id": b, "device": "virtual"}).json()
    assert sb["limits"]["clinician_cap"] is None and sb["limits"]["max_stimulation_s"] == 1800.0
    gate = station_api.ctx.station.refresh_status()["limits"]
    assert gate["clinician_cap"] is None and gate["max_stimulation_s"] == 1800.0
    r = client.post(f"/api/sessions/{sb['id']}/limits", json={"max_stimulation_s": 1e308})
    assert r.status_code == 422 and "max_stimulation_s" in r.text


def test_clear_fault_needs_a_fault_and_a_clinician(station_api, client):
    assert station_api.client.post("/api/runtime/clear-fault").status_code in (401, 403)
    r = client.post("/api/runtime/clear-fault")
    assert r.status_code == 409 and "no fault" in r.json()["detail"]


@pytest.mark.slow
def test_a_real_server_refuses_a_huge_body_stays_responsive_and_fesdash_estop_goes_round_it(tmp_path):
    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    data = tmp_path / "data"
    env = {**os.environ, "FESDASH_DATA_DIR": str(data), "FESDASH_VIRTUAL_SPEED": "1",
           "FESDASH_MAX_BODY_BYTES": str(1 << 20)}
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = _serve(exe, env, port, tmp_path / "serve.log")
    try:
        # 20 MB, streamed: 413 while it streams in (the rest drained or the connection closed).
        def chunks():
            for _ in range(20):
                yield b"x" * (1 << 20)
        try:
            r = httpx.post(f"{base}/api/participants", content=chunks(),
                           headers={"Content-Type": "application/json"}, timeout=30)
            assert r.status_code == 413
        except httpx.HTTPError:
            pass   # the server may close the connection on the rest of the body, which is allowed
        with httpx.Client(base_url=base, timeout=30) as c:
            big = c.post("/api/participants", content=b"[" + b"1," * (10 << 20) + b"1]",
                         headers={"Content-Type": "application/json"})
            assert big.status_code == 413
            assert c.get("/api/health").status_code == 200
            # An e-stop with a body far over the limit still stops.
            r = c.post("/api/estop", content=b"x" * (5 << 20), headers={"Content-Type": "text/plain"})
            assert r.status_code == 200 and r.json()["state"] == "estop"
        # The shell's e-stop needs neither HTTP nor the web process: its proxy settings are irrelevant.
        sock_path = str((data / "estop.sock").resolve())
        assert os.path.exists(sock_path)
        proc.send_signal(19)          # SIGSTOP: the web process is stuck; the control process is not
        try:
            out = subprocess.run([exe, "estop"], env={**env, "http_proxy": "http://127.0.0.1:9",
                                                      "HTTP_PROXY": "http://127.0.0.1:9"},
                                 capture_output=True, text=True, timeout=30)
        finally:
            proc.send_signal(18)      # SIGCONT
        assert out.returncode == 0, out.stderr
        assert "estop" in out.stdout
        # Over HTTP, --url ignores http_proxy (a proxy at port 9 would refuse the connection).
        out = subprocess.run([exe, "estop", "--url", base], env={**env, "http_proxy": "http://127.0.0.1:9"},
                             capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    # No control process: the shell's e-stop says so, and where to go instead.
    out = subprocess.run([exe, "estop"], env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 1 and "emergency switch" in out.stderr
