"""SIGKILL the server in the middle of a trial: the control process sees its pipe close, zeroes the
stimulator and exits; the server started again finds the trial ``interrupted`` with every sample up to at
most 0.5 s before the kill. Real processes at speed 1 (the kill happens in wall time)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.conftest import free_port

pytestmark = pytest.mark.slow


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out += [int(x) for x in (task / "children").read_text().split()]
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _serve(exe: str, env: dict, port: int, log: Path) -> subprocess.Popen:
    proc = subprocess.Popen([exe, "serve", "--port", str(port)], env=env, stdout=log.open("a"),
                            stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(log.read_text()[-3000:])
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.1)
    raise AssertionError("server did not start: " + log.read_text()[-3000:])


def test_sigkill_mid_trial_leaves_an_interrupted_trial_with_its_samples(tmp_path):
    from websockets.sync.client import connect

    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    env = {**os.environ, "FESDASH_DATA_DIR": str(tmp_path / "data"), "FESDASH_VIRTUAL_SPEED": "1"}
    subprocess.run([exe, "db", "upgrade"], env=env, check=True, capture_output=True)
    subprocess.run([exe, "user", "create", "ann", "--role", "clinician", "--password-stdin"], env=env,
                   input="long-password\n", text=True, check=True, capture_output=True)
    port, log = free_port(), tmp_path / "serve.log"
    proc = _serve(exe, env, port, log)
    base = f"http://127.0.0.1:{port}"
    try:
        c = httpx.Client(base_url=base, timeout=10)
        csrf = c.post("/api/auth/login", json={"username": "ann", "password": "long-password"}).json()
        c.headers["X-CSRF-Token"] = csrf["csrf_token"]
        pid = c.post("/api/participants", json={"code": "K1"}).json()["id"]
        r = c.post("/api/sessions", json={"participant_id": pid, "device": "virtual"})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        control = [p for p in _children(proc.pid) if _alive(p)]
        cookie = "; ".join(f"{k}={v}" for k, v in c.cookies.items())
        with connect(f"ws://127.0.0.1:{port}/api/sessions/{sid}/live",
                     additional_headers={"Cookie": cookie}) as ws:
            # Long steps: the trial is still running when the server is killed.
            r = c.post(f"/api/sessions/{sid}/max-voltage-test", json={"start": 5, "step": 5,
                                                                        "step_duration_s": 30})
            assert r.status_code == 202, r.text
            trial_id = r.json()["trial_id"]
            last_t, last_seen, first_seq = None, None, None
            until = time.monotonic() + 2.0
            while time.monotonic() < until:
                msg = json.loads(ws.recv(timeout=5))
                if msg["type"] == "samples":
                    mine = [s for s in msg["samples"] if s.get("trial_id") == trial_id]
                    if mine:
                        first_seq = first_seq if first_seq is not None else mine[0]["seq"]
                        last_t, last_seen = mine[-1]["t_s"], time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            killed_at = time.monotonic()
        proc.wait(timeout=10)
        assert last_t is not None
        # The station time at the kill is at least the newest sample seen plus the wall time since then.
        t_kill = last_t + (killed_at - last_seen)
        assert control, "no control process found"
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in control) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in control), "the control process outlived the server"
    finally:
        if proc.poll() is None:
            proc.kill()
    proc = _serve(exe, env, port, log)
    try:
        c = httpx.Client(base_url=base, timeout=10)
        csrf = c.post("/api/auth/login", json={"username": "ann", "password": "long-password"}).json()
        trial = c.get(f"/api/trials/{trial_id}").json()
        assert trial["status"] == "interrupted" and "server stopped" in trial["reason"]
        samples = c.get(f"/api/trials/{trial_id}/samples?format=json").json()["samples"]
        seqs, ts = samples["seq"], samples["t_s"]
        assert seqs[0] == first_seq and seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # none missing
        print(f"kill at station t = {t_kill:.3f} s; newest stored sample t = {ts[-1]:.3f} s")
        assert ts[-1] >= t_kill - 0.5, (ts[-1], t_kill)
        assert trial["sample_count"] == len(seqs)
        assert c.get(f"/api/sessions/{sid}").json()["status"] == "closed"
        # `fesdash estop` on the station, without credentials, latches the e-stop of the running server.
        out = subprocess.run([exe, "estop", "--url", base], env=env, capture_output=True, text=True,
                             timeout=30)
        assert out.returncode == 0, out.stderr
        deadline = time.monotonic() + 5
        while c.get("/api/runtime").json()["state"] != "estop" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert c.get("/api/runtime").json()["state"] == "estop"
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_estop_cli_says_when_no_dashboard_answers(capsys):
    from fesdash.cli import main

    assert main(["estop", "--url", f"http://127.0.0.1:{free_port()}", "--timeout", "1"]) == 1
    assert "emergency switch" in capsys.readouterr().err
