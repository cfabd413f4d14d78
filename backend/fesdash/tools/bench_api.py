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

``--flood``: the e-stop's latency while the server is flooded (``run_flood``, its own docstring).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import secrets
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Iterator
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
    parser.add_argument("--flood", action="store_true",
                        help="instead: e-stop latency under a log-in flood and a large upload")
    parser.add_argument("--estops", type=int, default=20, help="--flood: e-stops per phase (default 20)")
    parser.add_argument("--logins", type=int, default=200,
                        help="--flood: concurrent log-ins during the loaded phase (default 200)")
    parser.add_argument("--upload-mb", type=float, default=20.0,
                        help="--flood: size of the one upload during the loaded phase, MB (default 20)")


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
    if getattr(args, "flood", False):
        return run_flood(args)
    import httpx

    root = Path(tempfile.mkdtemp(prefix="fesdash-bench-api-"))
    port = _free_port()
    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    env = {**os.environ, "FESDASH_DATA_DIR": str(root), "FESDASH_VIRTUAL_SPEED": "1",
           "FESDASH_CONTROL_PERIOD_S": "0.01"}
    database_url = f"sqlite:///{root / 'fesdash.sqlite3'}"
    env["FESDASH_DATABASE_URL"] = database_url
    subprocess.run([exe, "db", "upgrade"], env=env, check=True, capture_output=True)
    password = secrets.token_urlsafe(18)  # drawn: a made-up one could be refused as too common
    subprocess.run([exe, "user", "create", "bench", "--role", "admin", "--password-stdin"], env=env,
                   input=password + "\n", text=True, check=True, capture_output=True)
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
        r = client.post("/api/auth/login", json={"username": "bench", "password": password})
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
    if result.get("benchmark") == "api --flood":
        return format_flood(result)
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


# ------------------------------------------------------------------------------------------- --flood
FLOOD_GOALS = {"loaded_p99_ms": 100.0, "loaded_max_ms": 250.0}
#: One log-in in this many uses the right password (the rest: a new wrong user name each, so that the
#: per-name limit never answers 429 without hashing and every attempt costs an Argon2 verification).
RIGHT_PASSWORD_EVERY = 10
#: The upload is streamed at this rate so that it is still arriving during the e-stops, as a slow
#: client's would be (at loopback speed 20 MB would be in within the first e-stop's wait).
UPLOAD_RATE_BYTES_S = 1_000_000
UPLOAD_CHUNK = 64 * 1024
#: The route the upload goes to: no log-in needed, JSON body (a name and a 20 MB password).
UPLOAD_PATH = "/api/auth/login"
#: Waits in the e-stop cycle; generous because on today's code every logged-in request waits for the
#: flooded thread pool (seconds to minutes).
STEP_TIMEOUT_S = 600.0
#: Events after which a started trial will not stimulate any more.
TRIAL_ENDS = ("procedure_refused", "procedure_aborted", "procedure_finished")
#: From "every log-in in flight" to the e-stop: time for them to reach the server and fill its pool.
SETTLE_S = 1.0
METHOD = ("upper bound of send -> latched, on CLOCK_MONOTONIC: min(answer received + the control "
          "process's own latency_s, estop_latency event received on the session's WebSocket) - sent")
CYCLE = ("each e-stop on a fresh stimulating state: max-voltage test started by the clinician, stimulation "
         "seen in its samples; loaded: every log-in put in flight 1 s before the e-stop, no new one from "
         "the e-stop until the next cycle; latch seen, release by the clinician")
#: Passwords are drawn for each run: a made-up one could be refused as too common by ``user create``.
CLINICIAN_NAME = "bench-clinician"
FLOOD_NAME = "bench-flood"


def _machine() -> dict[str, Any]:
    model = None
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    try:
        nproc = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        nproc = os.cpu_count()
    commit = None
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        out = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "--short",
                              "HEAD"], capture_output=True, text=True, timeout=10)
        commit = out.stdout.strip() or None
    return {"nproc": nproc, "cpu_model": model, "python": sys.version.split()[0],
            "load_average": [round(x, 2) for x in os.getloadavg()], "commit": commit}


@contextlib.contextmanager
def _dashboard(root: Path, users: list[tuple[str, str, str]]) -> Iterator[tuple[str, subprocess.Popen]]:
    """``fesdash serve`` on a free port with the scratch data directory ``root``, the paper virtual
    participant at real-time speed, 100 Hz, and ``users`` (name, password, role); stopped on exit."""
    port = _free_port()
    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    env = {**os.environ, "FESDASH_DATA_DIR": str(root), "FESDASH_VIRTUAL_SPEED": "1",
           "FESDASH_CONTROL_PERIOD_S": "0.01", "FESDASH_VIRTUAL_PARTICIPANT": "paper",
           "FESDASH_STIMULATOR": "virtual", "FESDASH_FORCE_SENSOR": "virtual",
           "FESDASH_DATABASE_URL": f"sqlite:///{root / 'fesdash.sqlite3'}"}
    subprocess.run([exe, "db", "upgrade"], env=env, check=True, capture_output=True)
    for name, password, role in users:
        subprocess.run([exe, "user", "create", name, "--role", role, "--password-stdin"], env=env,
                       input=password + "\n", text=True, check=True, capture_output=True)
    log_path = root / "serve.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([exe, "serve", "--port", str(port)], env=env, stdout=log,
                                stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        import httpx

        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{base}/api/health", timeout=2).status_code == 200:
                    break
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f"server did not start: {log_path.read_text()[-2000:]}")
            time.sleep(0.2)
        yield base, proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


class _Live:
    """The session's WebSocket, read by a thread: when each event arrived (``time.perf_counter``, the
    CLOCK_MONOTONIC every process here shares) and which trial last stimulated."""

    def __init__(self, url: str, cookie: str) -> None:
        from websockets.sync.client import connect

        self._ws = connect(url, additional_headers={"Cookie": cookie}, max_size=None, open_timeout=60)
        self._cond = threading.Condition()
        self.events: list[tuple[float, dict]] = []
        self._stimulating: set[str] = set()
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="bench-live", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for text in self._ws:
                now = time.perf_counter()
                msg = json.loads(text)
                with self._cond:
                    if msg.get("type") == "event":
                        self.events.append((now, msg["event"]))
                    elif msg.get("type") == "samples":
                        self._stimulating.update(str(r["trial_id"]) for r in msg["samples"]
                                                 if r.get("trial_id") is not None
                                                 and (r.get("stimulation") or 0) > 0)
                    self._cond.notify_all()
        except Exception as exc:  # the connection closed (end of the run) or broke: say which
            with self._cond:
                self.error = f"{type(exc).__name__}: {exc}"
                self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.events)

    def trial_end(self, trial_id: str) -> dict | None:
        """The event that ended (or refused) the trial, if one has arrived."""
        with self._cond:
            return next((e for _, e in self.events if e.get("kind") in TRIAL_ENDS
                         and str(e.get("trial_id")) == trial_id), None)

    def wait_stimulating(self, trial_id: str, timeout_s: float) -> dict | bool:
        """True once the trial's samples show stimulation; its end event if it ended (or was refused)
        without; False on timeout."""
        with self._cond:
            self._cond.wait_for(lambda: trial_id in self._stimulating or self.trial_end(trial_id) is not None,
                                timeout_s)
            return True if trial_id in self._stimulating else (self.trial_end(trial_id) or False)

    def wait_event(self, kind: str, since: int, timeout_s: float) -> tuple[float, dict] | None:
        def find() -> tuple[float, dict] | None:
            return next((e for e in self.events[since:] if e[1].get("kind") == kind), None)

        with self._cond:
            self._cond.wait_for(lambda: find() is not None, timeout_s)
            return find()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._ws.close()
        self._thread.join(5)


def _flood_process(base: str, logins: int, upload_bytes: int, password: str, conn: Any) -> None:
    """The load, in a process of its own so that its work does not delay the bench's clock readings:
    ``logins`` log-ins in flight while it runs (every ``RIGHT_PASSWORD_EVERY``-th as ``FLOOD_NAME`` with
    its ``password``), and one upload of ``upload_bytes`` from the first
    ``resume`` on. Messages from the parent: ``"resume"`` (answered ``("ready", in flight)`` once every
    log-in is in flight), ``"pause"`` (no new log-in; those in flight go on; answered ``("paused", in
    flight)``), ``"stop"`` (answered with the counts)."""
    conn.send(asyncio.run(_flood(base, logins, upload_bytes, password, conn)))
    conn.close()


async def _flood(base: str, logins: int, upload_bytes: int, password: str, conn: Any) -> dict[str, Any]:
    import httpx

    loop = asyncio.get_running_loop()
    stop, running = asyncio.Event(), asyncio.Event()
    answered: Counter[str] = Counter()
    errors: Counter[str] = Counter()
    in_flight = 0
    want_ready = False
    upload: dict[str, Any] = {"bytes": upload_bytes, "path": UPLOAD_PATH,
                              "rate_bytes_s": UPLOAD_RATE_BYTES_S, "status": None, "error": None,
                              "sent_bytes": 0, "seconds": None}
    tasks: list[asyncio.Task] = []

    def check_ready() -> None:
        nonlocal want_ready
        if want_ready and in_flight >= logins:
            want_ready = False
            conn.send(("ready", in_flight))

    def on_message() -> None:
        nonlocal want_ready
        try:
            what = conn.recv()
        except (EOFError, OSError):  # the bench is gone
            what = "stop"
        if what == "resume":
            start_upload()
            want_ready = True
            running.set()
            check_ready()
        elif what == "pause":
            running.clear()
            conn.send(("paused", in_flight))
        else:
            stop.set()
            running.set()  # the workers wake up and see ``stop``

    limits = httpx.Limits(max_connections=logins + 8, max_keepalive_connections=logins + 8)
    timeout = httpx.Timeout(STEP_TIMEOUT_S, connect=60.0)
    started = time.perf_counter()
    upload_started = False
    async with httpx.AsyncClient(base_url=base, timeout=timeout, limits=limits) as client:

        async def login(worker: int) -> None:
            nonlocal in_flight
            k = 0
            while True:
                await running.wait()
                if stop.is_set():
                    return
                k += 1
                if k % RIGHT_PASSWORD_EVERY == 0:
                    body = {"username": FLOOD_NAME, "password": password}
                else:
                    body = {"username": f"flood-{worker}-{k}", "password": "not-the-password"}
                in_flight += 1
                check_ready()
                try:
                    r = await client.post("/api/auth/login", json=body)
                    answered[str(r.status_code)] += 1
                except httpx.HTTPError as exc:
                    errors[type(exc).__name__] += 1
                    await asyncio.sleep(0.1)  # a refused connection must not become a busy loop
                finally:
                    in_flight -= 1
                client.cookies.clear()  # a right password's session cookie is not needed

        async def upload_body() -> Any:
            head, tail = b'{"username": "bench-upload", "password": "', b'"}'
            fill = max(0, upload_bytes - len(head) - len(tail))
            yield head
            upload["sent_bytes"] += len(head)
            sent = 0
            while sent < fill:
                n = min(UPLOAD_CHUNK, fill - sent)
                yield b"x" * n
                sent += n
                upload["sent_bytes"] += n
                await asyncio.sleep(n / UPLOAD_RATE_BYTES_S)
            yield tail
            upload["sent_bytes"] += len(tail)

        async def send_upload() -> None:
            t0 = time.perf_counter()
            try:
                r = await client.post(UPLOAD_PATH, content=upload_body(),
                                      headers={"Content-Type": "application/json",
                                               "Content-Length": str(max(upload_bytes, 45))})
                upload["status"] = r.status_code
            except httpx.HTTPError as exc:  # e.g. a server that answers 413 and closes mid-upload
                upload["error"] = type(exc).__name__
            upload["seconds"] = round(time.perf_counter() - t0, 3)

        def start_upload() -> None:
            nonlocal upload_started
            if upload_bytes > 0 and not upload_started:
                upload_started = True
                tasks.append(asyncio.create_task(send_upload()))

        tasks.extend(asyncio.create_task(login(i)) for i in range(logins))
        loop.add_reader(conn.fileno(), on_message)
        conn.send(("started", 0))
        await stop.wait()
        loop.remove_reader(conn.fileno())
        unanswered = in_flight
        upload_done = upload["seconds"] is not None
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    if upload_bytes > 0 and not upload_done:
        upload["error"] = upload["error"] or "still streaming or waiting for its answer when the run ended"
    return {"logins": {"concurrency": logins, "answered": dict(sorted(answered.items())),
                       "errors": dict(sorted(errors.items())), "in_flight_at_end": unanswered,
                       "right_password_every": RIGHT_PASSWORD_EVERY,
                       "seconds": round(time.perf_counter() - started, 3)},
            "upload": upload}


class _Flood:
    """The bench's end of ``_flood_process``."""

    def __init__(self, base: str, logins: int, upload_bytes: int, password: str) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, there = ctx.Pipe()
        self._proc = ctx.Process(target=_flood_process, args=(base, logins, upload_bytes, password, there),
                                 name="bench-flood", daemon=True)
        self._proc.start()
        there.close()
        self._expect("started", 120)

    def _expect(self, kind: str, timeout_s: float) -> Any:
        if not self._conn.poll(timeout_s):
            raise RuntimeError(f"the flood process did not answer ({kind}) within {timeout_s:g} s")
        got = self._conn.recv()
        if not (isinstance(got, tuple) and got[0] == kind):
            raise RuntimeError(f"the flood process answered {got!r}, not {kind}")
        return got[1]

    def resume(self) -> int:
        """Every log-in in flight (returns how many)."""
        self._conn.send("resume")
        return self._expect("ready", 120)

    def pause(self) -> None:
        self._conn.send("pause")

    def paused(self) -> int:
        """The answer to ``pause``: how many log-ins were in flight when it arrived."""
        return self._expect("paused", 120)

    def stop(self) -> dict[str, Any]:
        try:
            self._conn.send("stop")
            if self._conn.poll(STEP_TIMEOUT_S):
                while True:
                    got = self._conn.recv()
                    if isinstance(got, dict):
                        return got
            return {"error": "the flood process did not report"}
        finally:
            self._proc.join(30)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(10)


def _summary(values_ms: list[float]) -> dict[str, Any]:
    if not values_ms:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    return {"p50": round(_pct(values_ms, 50), 2), "p99": round(_pct(values_ms, 99), 2),
            "max": round(max(values_ms), 2), "n": len(values_ms)}


def _retrying(fn: Any, what: str, refused: Counter[str], deadline_s: float = STEP_TIMEOUT_S) -> Any:
    """``fn()`` until it answers 2xx. A 409 (not now: still ramping down), a 429/503 (busy) or a 5xx (a
    server overwhelmed by the flood) is counted in ``refused`` and tried again: the bench measures the
    e-stop, and the preparation of its next state may take as long as the loaded server needs."""
    deadline = time.monotonic() + deadline_s
    while True:
        r = fn()
        if r.status_code < 300:
            return r
        refused[f"{what}: {r.status_code}"] += 1
        if not (r.status_code in (409, 429) or r.status_code >= 500) or time.monotonic() > deadline:
            raise RuntimeError(f"{what}: HTTP {r.status_code} {r.text[:300]}")
        time.sleep(0.2)


class _Patient:
    """The clinician's client. A request that fails in transport is sent again (up to 5 times) and
    counted: under the flood the server closes idle keep-alive connections as they are being reused.
    A start whose answer was lost that way is found again by ``_running_trial``."""

    def __init__(self, client: Any, counts: Counter[str]) -> None:
        self.client = client
        self.counts = counts

    def request(self, method: str, url: str, **kwargs: Any) -> Any:
        import httpx

        for attempt in range(5):
            try:
                return self.client.request(method, url, **kwargs)
            except httpx.TransportError as exc:
                if attempt == 4:
                    raise
                self.counts[f"{method} {url.split('/')[-1]}: {type(exc).__name__}"] += 1
                time.sleep(0.5)
        raise AssertionError("unreachable")

    def get(self, url: str, **kwargs: Any) -> Any:
        return self.request("GET", url, **kwargs)

    def post(self, url: str, **kwargs: Any) -> Any:
        return self.request("POST", url, **kwargs)


def _running_trial(clinician: Any) -> str | None:
    """The trial of the procedure the station is running, if any (not ending)."""
    proc = ((clinician.get("/api/runtime").json().get("station") or {}).get("procedure")) or {}
    if proc.get("trial_id") is not None and not proc.get("ending"):
        return str(proc["trial_id"])
    return None


def _clear_fault(clinician: Any, refused: Counter[str]) -> None:
    """If the station is in fault (a late tick on a loaded machine, say), count it by its reason and
    clear it as the clinician: the bench goes on, and the report says how often that happened."""
    runtime = clinician.get("/api/runtime").json()
    if runtime.get("state") != "fault" or not runtime.get("running"):
        return
    reason = (runtime.get("station") or {}).get("fault_reason") or "?"
    refused[f"fault cleared: {reason[:160]}"] += 1
    r = clinician.post("/api/runtime/clear-fault")
    if r.status_code in (404, 405):  # older servers: the release clears a fault whose cause is gone
        clinician.post("/api/estop/release")


def _release(clinician: Any, refused: Counter[str]) -> None:
    """Release the latch as the clinician; a busy server is asked again, and a 409 with nothing latched
    (a fault instead: cleared before the next start) ends it."""
    deadline = time.monotonic() + STEP_TIMEOUT_S
    while True:
        r = clinician.post("/api/estop/release")
        if r.status_code < 300:
            return
        refused[f"release: {r.status_code}"] += 1
        if r.status_code == 409:
            if clinician.get("/api/runtime").json().get("state") != "estop":
                return
        elif not (r.status_code == 429 or r.status_code >= 500):
            raise RuntimeError(f"release: HTTP {r.status_code} {r.text[:300]}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"release: not done within {STEP_TIMEOUT_S:g} s: {dict(refused)}")
        time.sleep(0.2)


def _wait_station(clinician: Any, timeout_s: float = 60.0) -> None:
    """Until the dashboard reports its control process running; refuses to measure without one."""
    deadline = time.monotonic() + timeout_s
    while True:
        runtime = clinician.get("/api/runtime").json()
        if runtime.get("running"):
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"the dashboard's control process is not running: {runtime.get('error')}")
        time.sleep(0.5)


def _estop_cycle(clinician: Any, estop: Any, live: _Live, sid: int, label: str,
                 flood: _Flood | None = None) -> dict[str, Any]:
    """One e-stop on a fresh stimulating state: the clinician starts the max-voltage test (levels from
    10 in steps of 1, 60 s each: it stimulates for 20 minutes unless stopped), its samples show
    stimulation, then (with ``flood``) every log-in of the flood is put in flight and given
    ``SETTLE_S`` to reach the server; the e-stop is sent, the station's ``estop_latency`` event awaited,
    and the clinician releases the latch.

    The flood sends no new log-in from the e-stop on until the next one: the log-ins in flight at the
    send are the load the e-stop meets (all of them are still being answered while it waits), and the
    release and the restart, which wait in the same thread pool as the log-ins, are not queued behind
    a fresh flood each time (on today's code that made one cycle take 8 minutes)."""
    t_prepare = time.perf_counter()
    refused: Counter[str] = Counter()
    deadline = time.monotonic() + STEP_TIMEOUT_S
    in_flight = None
    while True:
        if time.monotonic() > deadline:
            raise RuntimeError(f"no stimulating state within {STEP_TIMEOUT_S:g} s: {dict(refused)}")
        r = clinician.post(f"/api/sessions/{sid}/max-voltage-test", json={
            "start": 10, "step": 1, "step_duration_s": 60, "ceiling": 30})
        adopted = None
        if r.status_code >= 300:
            refused[f"start: {r.status_code}"] += 1
            if r.status_code == 409:
                adopted = _running_trial(clinician)  # a start whose answer was lost (sent again)
                if adopted is None:
                    _clear_fault(clinician, refused)
            elif not (r.status_code == 429 or r.status_code >= 500):
                raise RuntimeError(f"start: HTTP {r.status_code} {r.text[:300]}")
            if adopted is None:
                time.sleep(0.2)
                continue
        trial_id = adopted or str(r.json()["trial_id"])
        got = live.wait_stimulating(trial_id, max(1.0, deadline - time.monotonic()))
        if got is False:
            raise RuntimeError(f"trial {trial_id} never stimulated ({live.error or 'no samples'})")
        if got is not True:
            # Accepted, then refused or ended by the station (the start reached it after its deadline,
            # a fault): start again.
            refused[f"start: {got.get('kind')}"] += 1
            continue
        if flood is not None:
            flood.resume()
            time.sleep(SETTLE_S)
            flood.pause()
        if live.trial_end(trial_id) is None:
            break
        # It stopped during the settling (a fault from a late tick on a loaded machine): not the
        # state to measure an e-stop on.
        refused["start: trial ended before the e-stop"] += 1
        if flood is not None:
            flood.paused()
    prepared_s = time.perf_counter() - t_prepare
    mark = live.mark()
    sent = time.perf_counter()
    try:
        answer = estop.post("/api/estop", json={"source": f"bench-{label}"})
        answered, status = time.perf_counter(), answer.status_code
    except Exception as exc:  # noqa: BLE001 - the event below still tells whether it latched
        answered, status = None, type(exc).__name__
    found = live.wait_event("estop_latency", mark, STEP_TIMEOUT_S)
    if flood is not None:
        in_flight = flood.paused()
    row: dict[str, Any] = {"label": label, "trial_id": trial_id, "logins_in_flight": in_flight,
                           "answer_status": status,
                           "answer_ms": None if answered is None else round((answered - sent) * 1e3, 3),
                           "latched": found is not None, "control_latency_ms": None, "event_ms": None,
                           "latency_ms": None, "prepare_s": round(prepared_s, 3)}
    if found is not None:
        arrived, event = found
        row["event_ms"] = round((arrived - sent) * 1e3, 3)
        bounds = [arrived - sent]
        if event.get("latency_s") is not None:
            row["control_latency_ms"] = round(event["latency_s"] * 1e3, 3)
            if answered is not None:
                bounds.append(answered - sent + event["latency_s"])
        row["latency_ms"] = round(min(bounds) * 1e3, 3)
    end = live.trial_end(trial_id)
    row["trial_end"] = None if end is None else {"kind": end.get("kind"), "reason": end.get("reason")}
    t_release = time.perf_counter()
    _release(clinician, refused)
    row["release_s"] = round(time.perf_counter() - t_release, 3)
    row["preparation_refused"] = dict(refused)
    return row


def run_flood(args: argparse.Namespace) -> dict[str, Any]:
    """``fesdash bench api --flood``: the e-stop's latency with the dashboard quiet, then under a flood
    (``--logins`` concurrent log-ins, each an Argon2 verification, and one ``--upload-mb`` upload
    streamed to ``POST /api/auth/login``), ``--estops`` of each, each on a fresh stimulating state
    (``_estop_cycle``).

    The latency is from the moment the bench sends ``POST /api/estop`` to the moment the station
    latched. The station's ``estop_latency`` event carries only its own part (``latency_s``: from the
    web process's call to the latch, measured in the control process) and no absolute time, and
    polling ``GET /api/runtime`` would measure the poll (it waits in the same flooded thread pool).
    So the figure is an upper bound on the bench's clock (``perf_counter``, CLOCK_MONOTONIC): the
    latch happened ``latency_s`` after the web process called the station, which was before the answer
    arrived; and it happened before the event reached the bench. The smaller of the two bounds is
    reported (``METHOD``), and both parts are kept per e-stop."""
    import httpx

    if args.estops < 1:
        raise ValueError("--estops: at least 1")
    if args.logins < 0:
        raise ValueError("--logins: 0 or more")
    if not args.upload_mb >= 0:  # also refuses NaN
        raise ValueError("--upload-mb: 0 or more")
    upload_bytes = int(args.upload_mb * 1_000_000)
    machine = _machine()
    root = Path(tempfile.mkdtemp(prefix="fesdash-bench-flood-"))
    clinician_password, flood_password = secrets.token_urlsafe(18), secrets.token_urlsafe(18)
    users = [(CLINICIAN_NAME, clinician_password, "clinician"), (FLOOD_NAME, flood_password, "clinician")]
    started = time.perf_counter()
    try:
        with _dashboard(root, users) as (base, _proc):
            # Idle connections are dropped by the client before uvicorn's 5 s keep-alive timeout closes
            # them under its feet (a reset request otherwise).
            limits = httpx.Limits(keepalive_expiry=1.0)
            raw = httpx.Client(base_url=base, timeout=STEP_TIMEOUT_S, limits=limits)
            estop = httpx.Client(base_url=base, timeout=STEP_TIMEOUT_S, limits=limits)  # no credentials
            r = raw.post("/api/auth/login", json={"username": CLINICIAN_NAME, "password": clinician_password})
            r.raise_for_status()
            raw.headers["X-CSRF-Token"] = r.json()["csrf_token"]
            transport_retries: Counter[str] = Counter()
            clinician = _Patient(raw, transport_retries)
            setup: Counter[str] = Counter()
            _wait_station(clinician)
            pid = _retrying(lambda: clinician.post("/api/participants", json={"code": "BENCH-FLOOD"}),
                            "participant", setup).json()["id"]
            # 503 while the control process is still starting on a busy machine: tried again
            sid = _retrying(lambda: clinician.post("/api/sessions", json={
                "participant_id": pid, "device": "virtual", "virtual_participant": "paper"}),
                "session", setup).json()["id"]
            cookie = "; ".join(f"{k}={v}" for k, v in raw.cookies.items())
            live = _Live(base.replace("http", "ws", 1) + f"/api/sessions/{sid}/live", cookie)
            try:
                quiet = [_estop_cycle(clinician, estop, live, sid, f"quiet-{i}") for i in range(args.estops)]
                flood = _Flood(base, args.logins, upload_bytes, flood_password)
                try:
                    t_loaded = time.perf_counter()
                    loaded = [_estop_cycle(clinician, estop, live, sid, f"loaded-{i}", flood)
                              for i in range(args.estops)]
                    loaded_s = time.perf_counter() - t_loaded
                finally:
                    load = flood.stop()
            finally:
                live.close()
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    q = _summary([row["latency_ms"] for row in quiet if row["latency_ms"] is not None])
    q_load = _summary([row["latency_ms"] for row in loaded if row["latency_ms"] is not None])
    q["requested"], q_load["requested"] = args.estops, args.estops

    def ratio(key: str) -> float | None:
        a, b = q_load[key], q[key]
        return round(a / b, 1) if a is not None and b else None

    complete = q_load["n"] == args.estops
    met = {"loaded_p99_ms": complete and q_load["p99"] <= FLOOD_GOALS["loaded_p99_ms"],
           "loaded_max_ms": complete and q_load["max"] <= FLOOD_GOALS["loaded_max_ms"]}
    machine["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    in_flight = [row["logins_in_flight"] for row in loaded if row["logins_in_flight"] is not None]
    refused: Counter[str] = Counter()
    for row in quiet + loaded:
        refused.update(row["preparation_refused"])
    return {
        "benchmark": "api --flood",
        "command": "fesdash bench api --flood" + (
            f" --estops {args.estops}" if args.estops != 20 else "") + (
            f" --logins {args.logins}" if args.logins != 200 else "") + (
            f" --upload-mb {args.upload_mb:g}" if args.upload_mb != 20 else ""),
        "method": METHOD,
        "cycle": CYCLE,
        "estop_latency_ms": {"quiet": q, "loaded": q_load},
        "ratio_loaded_over_quiet": {"p50": ratio("p50"), "p99": ratio("p99"), "max": ratio("max")},
        "parts_ms": {phase: {"answer": _summary([r["answer_ms"] for r in rows if r["answer_ms"] is not None]),
                             "control": _summary([r["control_latency_ms"] for r in rows
                                                  if r["control_latency_ms"] is not None]),
                             "event": _summary([r["event_ms"] for r in rows if r["event_ms"] is not None])}
                     for phase, rows in (("quiet", quiet), ("loaded", loaded))},
        "load": {**load, "logins_in_flight_at_estop": {"min": min(in_flight, default=None),
                                                       "max": max(in_flight, default=None)},
                 "loaded_phase_s": round(loaded_s, 1)},
        "preparation_refused": dict(sorted(refused.items())),
        "clinician_requests_resent": dict(sorted(transport_retries.items())),
        "goals": FLOOD_GOALS,
        "met": met,
        "machine": machine,
        "seconds": round(time.perf_counter() - started, 1),
        "estops": {"quiet": quiet, "loaded": loaded},
    }


def format_flood(result: dict[str, Any]) -> str:
    lat, parts, load = result["estop_latency_ms"], result["parts_ms"], result["load"]
    m = result["machine"]

    def cell(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    lines = [f"e-stop latency, {result['method']}",
             f"{result['cycle']}",
             "",
             "| phase | latched / sent | p50 ms | p99 ms | max ms | answer p50 / max ms "
             "| control p50 / max ms |",
             "|---|---|---|---|---|---|---|"]
    for phase in ("quiet", "loaded"):
        s, a, c = lat[phase], parts[phase]["answer"], parts[phase]["control"]
        lines.append(f"| {phase} | {s['n']} / {s['requested']} | {cell(s['p50'])} | {cell(s['p99'])} | "
                     f"{cell(s['max'])} | {cell(a['p50'])} / {cell(a['max'])} | "
                     f"{cell(c['p50'])} / {cell(c['max'])} |")
    r = result["ratio_loaded_over_quiet"]
    lines += ["",
              f"loaded / quiet: p50 x{r['p50']}, p99 x{r['p99']}, max x{r['max']}",
              f"load: {load.get('logins', {}).get('concurrency')} concurrent log-ins, answered "
              f"{load.get('logins', {}).get('answered')}, errors {load.get('logins', {}).get('errors')}, "
              f"{load.get('logins', {}).get('in_flight_at_end')} in flight at the end; upload "
              f"{load.get('upload', {}).get('bytes', 0) / 1e6:g} MB to {load.get('upload', {}).get('path')}: "
              f"status {load.get('upload', {}).get('status')}, error {load.get('upload', {}).get('error')}, "
              f"{load.get('upload', {}).get('seconds')} s; loaded phase {load.get('loaded_phase_s')} s",
              f"retried or cleared while preparing the e-stops (start, release, faults): "
              f"{result.get('preparation_refused') or 'none'}",
              f"goals under load (p99 <= {result['goals']['loaded_p99_ms']:g} ms, max <= "
              f"{result['goals']['loaded_max_ms']:g} ms): {result['met']}",
              f"machine: {m['nproc']} CPUs ({m['cpu_model']}), load average {m['load_average']} -> "
              f"{m.get('load_average_end')}, commit {m['commit']}, run {result['seconds']} s"]
    return "\n".join(lines)
