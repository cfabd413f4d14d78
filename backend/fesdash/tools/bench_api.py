"""The server under load: live-stream latency to 10 WebSocket clients, the loop's lateness meanwhile,
listing 10,000 trials, exporting a 10-minute trial as CSV.

Starts a real ``fesdash serve`` (its own control process, virtual participant at speed 1, 100 Hz) on a
free port with a scratch data directory, seeds the store, and measures over HTTP and WebSocket as a
browser would. Sample-to-client latency: the control process stamps no wall time on a record, but at
speed 1 its tick ``k`` runs at ``t0 + k h`` on ``time.perf_counter`` (the same monotonic clock in every
process on Linux), so ``arrival - t_s = t0 + latency``. ``t0`` is taken from the fastest record of the run
(the last record of a batch, which waits for nothing but the pipe and the socket): latencies are measured
above that one, i.e. they are low by that record's own latency (the pipe, one JSON encoding and one
WebSocket frame on loopback: about a millisecond).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

GOALS = {"latency_p95_ms": 60.0, "list_trials_ms": 100.0, "export_csv_s": 1.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--clients", type=int, default=10, help="WebSocket clients (default 10)")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds of live streaming (default 20)")
    parser.add_argument("--trials", type=int, default=10_000, help="trials in the store for the listing")
    parser.add_argument("--export-minutes", type=float, default=10.0, help="length of the exported trial")
    parser.add_argument("--keep", action="store_true", help="keep the scratch data directory")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def _seed(database_url: str, n_trials: int, export_minutes: float) -> int:
    """``n_trials`` finished trials over 100 sessions, and one tracking trial of ``export_minutes`` at
    100 Hz in 0.5 s chunks; returns the long trial's id."""
    from sqlalchemy import insert

    from fesdash.store.engine import make_engine, make_session_factory
    from fesdash.store.models import Trial, utcnow
    from fesdash.store.repositories import participants, sessions, trials

    engine = make_engine(database_url)
    with make_session_factory(engine)() as db:
        p = participants.create_participant(db, "BENCH-1")
        session_ids = [sessions.create_session(db, p.id, "virtual", None, None).id for _ in range(100)]
        now = utcnow()
        metrics = {"max": 1.2, "mean": 0.3, "mode": 0.2, "std": 0.25, "rmse": 0.4, "overshoot": 3.0,
                   "rise_time_s": 0.9, "settling_time_s": 1.4, "window_s": [2.0, 7.0]}
        rows = [{"session_id": session_ids[i % 100], "kind": "tracking", "status": "completed",
                 "parameters": {"controller": "hybrid-adrc", "reference": {"kind": "step", "amplitude": 10},
                                "duration_s": 7}, "metrics": metrics, "notes": "", "sample_count": 700,
                 "clamp_count": 0, "started_at": now, "ended_at": now} for i in range(n_trials)]
        db.execute(insert(Trial), rows)
        long = trials.create_trial(db, session_ids[0], "tracking", {"controller": "pid", "duration_s":
                                                                    export_minutes * 60}, None)
        n = int(export_minutes * 60 * 100)
        rng = np.random.default_rng(0)
        force = 10 + rng.normal(0, 0.3, n)
        for start in range(0, n, 50):
            stop = min(start + 50, n)
            records = [{"seq": k, "t_s": k * 0.01, "reference_n": 10.0, "force_n": force[k], "force_x_n": 0.1,
                        "force_y_n": 0.2, "force_z_n": force[k], "command": 40.0 + force[k],
                        "stimulation": 40.0,
                        "ceiling": 80.0, "z1": force[k], "z2": 0.0, "z3": 0.1, "flags": 0}
                       for k in range(start, stop)]
            trials.add_chunk(db, long.id, records)
        trials.finish_trial(db, long, "completed", metrics=metrics)
        db.commit()
        long_id = long.id
    engine.dispose()
    return long_id


def run(args: argparse.Namespace) -> dict[str, Any]:
    import httpx

    root = Path(tempfile.mkdtemp(prefix="fesdash-bench-api-"))
    port = _free_port()
    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    env = {**os.environ, "FESDASH_DATA_DIR": str(root), "FESDASH_VIRTUAL_SPEED": "1",
           "FESDASH_CONTROL_PERIOD_S": "0.01"}
    database_url = f"sqlite:///{root / 'fesdash.sqlite3'}"
    env["FESDASH_DATABASE_URL"] = database_url
    subprocess.run([exe, "db", "upgrade"], env=env, check=True, capture_output=True)
    subprocess.run([exe, "user", "create", "bench", "--role", "admin", "--password-stdin"], env=env,
                   input="bench-password\n", text=True, check=True, capture_output=True)
    long_trial = _seed(database_url, args.trials, args.export_minutes)
    log = open(root / "serve.log", "w")  # noqa: SIM115 - closed in finally
    proc = subprocess.Popen([exe, "serve", "--port", str(port)], env=env, stdout=log,
                            stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        client = httpx.Client(base_url=base, timeout=30)
        deadline = time.monotonic() + 60
        while True:
            try:
                if client.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f"server did not start: {(root / 'serve.log').read_text()[-2000:]}")
            time.sleep(0.2)
        r = client.post("/api/auth/login", json={"username": "bench", "password": "bench-password"})
        client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
        token = client.post("/api/auth/tokens", json={"name": "bench"}).json()["token"]
        api = httpx.Client(base_url=base, timeout=30, headers={"Authorization": f"Bearer {token}"})
        result: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
        result["list_trials_ms"] = _time_requests(api, "/api/trials?limit=100", 30)
        result["list_trials_ms"]["trials_in_store"] = args.trials + 1
        result["list_trials_1000_ms"] = _time_requests(api, "/api/trials?limit=1000", 10)
        csv_ms = _time_requests(api, f"/api/trials/{long_trial}/samples?format=csv", 5)
        result["export_csv_s"] = {k: round(v / 1000, 3) for k, v in csv_ms.items() if k != "bytes"}
        result["export_csv_s"]["rows"] = int(args.export_minutes * 60 * 100)
        result["export_csv_s"]["bytes"] = csv_ms["bytes"]
        result.update(asyncio.run(_live(api, base, token, args)))
        result["goals"] = GOALS
        expected = args.clients * args.seconds / 0.01
        complete = result["latency_ms"]["samples_received"] >= 0.9 * expected
        result["latency_ms"]["samples_expected"] = int(expected)
        latency_ok = complete and result["latency_ms"]["p95"] <= GOALS["latency_p95_ms"]
        result["met"] = {"latency_p95_ms": latency_ok,
                         "list_trials_ms": result["list_trials_ms"]["p50"] <= GOALS["list_trials_ms"],
                         "export_csv_s": result["export_csv_s"]["p50"] <= GOALS["export_csv_s"]}
        return result
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


def _time_requests(api, path: str, n: int) -> dict[str, float]:  # noqa: ANN001
    times, size = [], 0
    for _ in range(n):
        t = time.perf_counter()
        r = api.get(path)
        times.append((time.perf_counter() - t) * 1000)
        r.raise_for_status()
        size = len(r.content)
    return {"p50": round(statistics.median(times), 2), "p95": round(_pct(times, 95), 2),
            "max": round(max(times), 2), "bytes": size}


async def _live(api, base: str, token: str, args: argparse.Namespace) -> dict[str, Any]:  # noqa: ANN001
    import websockets

    pid = api.post("/api/participants", json={"code": "BENCH-LIVE"}).json()["id"]
    session = api.post("/api/sessions", json={"participant_id": pid, "device": "virtual",
                                              "virtual_participant": "paper"})
    session.raise_for_status()
    sid = session.json()["id"]
    url = base.replace("http", "ws") + f"/api/sessions/{sid}/live"
    arrivals: list[list[tuple[float, float, int]]] = [[] for _ in range(args.clients)]
    stop = asyncio.Event()

    async def listen(i: int) -> None:
        async with websockets.connect(url, additional_headers={"Authorization": f"Bearer {token}"},
                                      max_size=None) as ws:
            while not stop.is_set():
                try:
                    text = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                now = time.perf_counter()
                msg = json.loads(text)
                if msg.get("type") == "samples":
                    arrivals[i].extend((now, s["t_s"], s["seq"]) for s in msg["samples"]
                                       if s.get("trial_id") is not None)

    tasks = [asyncio.create_task(listen(i)) for i in range(args.clients)]
    await asyncio.sleep(1.0)
    # A 100 Hz trial that stimulates for the whole measurement: the staircase's first levels, held long.
    trial = api.post(f"/api/sessions/{sid}/max-voltage-test",
                     json={"start": 10, "step": 2, "step_duration_s": args.seconds + 5, "ceiling": 60})
    trial.raise_for_status()
    await asyncio.sleep(args.seconds)
    stop.set()
    await asyncio.gather(*tasks, return_exceptions=True)
    api.post(f"/api/sessions/{sid}/stop")
    trial_id = trial.json()["trial_id"]
    record: dict = {}
    for _ in range(100):  # the trial's own loop figures are in its record once it has ended
        record = api.get(f"/api/trials/{trial_id}").json()
        if record["status"] != "running":
            break
        await asyncio.sleep(0.1)
    offsets = [now - t_s for rows in arrivals for now, t_s, _ in rows]
    t0 = min(offsets) if offsets else 0.0
    latencies, gaps, received = [], 0, 0
    for rows in arrivals:
        seqs = [s for _, _, s in rows]
        gaps += sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if b != a + 1)
        received += len(rows)
        latencies.extend((now - (t0 + t_s)) * 1000 for now, t_s, _ in rows)
    loop = (record.get("result") or {}).get("loop") or {}
    return {"latency_ms": {"p50": round(_pct(latencies, 50), 2), "p95": round(_pct(latencies, 95), 2),
                           "max": round(max(latencies), 2) if latencies else None,
                           "clients": args.clients, "reference": "above the fastest record",
                           "samples_received": received, "sequence_gaps": gaps},
            "loop_during_stream": loop,
            "trial": {"status": record.get("status"), "reason": record.get("reason"),
                      "samples": record.get("sample_count")}}


def format_text(result: dict[str, Any]) -> str:
    lat, lst, csv = result["latency_ms"], result["list_trials_ms"], result["export_csv_s"]
    loop = result.get("loop_during_stream") or {}
    lines = [
        f"live stream, {lat['clients']} WebSocket clients, 100 Hz trial: sample-to-client latency "
        f"p50 {lat['p50']} ms, p95 {lat['p95']} ms, max {lat['max']} ms (above the fastest record), "
        f"{lat['samples_received']} samples received, {lat['sequence_gaps']} sequence gaps",
        f"control loop meanwhile: {json.dumps(loop)}",
        f"the streamed trial: {json.dumps(result.get('trial'))} "
        f"({lat['samples_received']} of {lat.get('samples_expected')} samples expected)",
        f"GET /api/trials?limit=100 with {lst['trials_in_store']} trials: p50 {lst['p50']} ms, "
        f"p95 {lst['p95']} ms",
        f"GET /api/trials?limit=1000: p50 {result['list_trials_1000_ms']['p50']} ms",
        f"CSV export of a {csv['rows']}-row trial ({csv['bytes'] / 1e6:.1f} MB): p50 {csv['p50']} s, "
        f"max {csv['max']} s",
        f"goals met: {result['met']}",
    ]
    return "\n".join(lines)
