"""Control loop: lateness, overruns and e-stop latency of the control process under a busy web process.

Runs the control process (``runtime.process``, spawned) against the virtual participant at real speed,
stimulating (a slow max-voltage staircase that stays far below the tolerance), while this process is kept
busy the way the web server is: a thread doing JSON encoding and numpy work without pause, and a sink that
receives and JSON-encodes every sample batch. Every ``--estop-every`` seconds it sends an e-stop, reads the
latency the control process measured (from the request's ``perf_counter`` in this process to the zero
written to the stimulator over there: both are CLOCK_MONOTONIC), releases it and starts again.

Keys: ``lateness_ms`` (``p50``, ``p99``, ``max``), ``overruns``, ``estop_latency_ms`` (``p50``, ``p99``,
``max``), plus ``ticks``, ``rate_hz``, ``seconds``, ``estops``, ``samples_received``, ``dropped_batches``,
``realtime`` (pinning, scheduler) and ``load_iterations``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import queue
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the web process keeps numpy to one thread (DESIGN s. 2)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fesdash.runtime.process import ControlConfig  # noqa: E402
from fesdash.runtime.station import StationClient  # noqa: E402


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rate", type=float, default=100.0, help="loop rate in Hz (100 .. 2000)")
    parser.add_argument("--seconds", type=float, default=30.0, help="how long to measure")
    parser.add_argument("--estop-every", type=float, default=1.5, help="seconds between e-stops")
    parser.add_argument("--no-load", action="store_true", help="leave this process idle (for comparison)")
    parser.add_argument("--load", action="store_true",
                        help="instead: whole sessions at real time under a station's ordinary load (a "
                             "headless Chromium on the live screen, a busy process, API requests), half of "
                             "them on the emulated serial devices; counts the faults")
    parser.add_argument("--sessions", type=int, default=20,
                        help="with --load: how many sessions (default 20)")
    parser.add_argument("--tracking-s", type=float, default=16.0, help="with --load: tracking trial length")
    parser.add_argument("--compare", metavar="REV", default=None,
                        help="with --load: run every session on git revision REV too (e.g. the code without "
                             "a fix), alternating with this tree")
    parser.add_argument("--busy", type=int, default=1, help="with --load: busy processes (default 1)")
    parser.add_argument("--no-browser", action="store_true", help="with --load: no browser (for comparison)")
    parser.add_argument("--keep", action="store_true", help="with --load: keep the scratch directory (logs)")


class _BusySink:
    """Receives every batch and encodes it, as the WebSocket hub does."""

    def __init__(self) -> None:
        self.samples = 0
        self.bytes = 0

    def on_samples(self, batch: list[dict]) -> None:
        self.samples += len(batch)
        self.bytes += len(json.dumps(batch))

    def on_event(self, event: dict) -> None:
        json.dumps(event, default=str)


def _load(stop: threading.Event, counter: list[int]) -> None:
    rng = np.random.default_rng(0)
    a = rng.standard_normal((120, 120))
    payload = {"t_s": list(rng.standard_normal(2000)), "force_n": list(rng.standard_normal(2000))}
    while not stop.is_set():
        json.dumps(payload)
        np.linalg.solve(a @ a.T + np.eye(120), rng.standard_normal(120))
        np.fft.rfft(rng.standard_normal(8192))
        counter[0] += 1


def _start_stimulating(client: StationClient, n: int, seconds: float) -> str:
    trial = f"bench-{n}"
    client.start_max_voltage_test(trial, start=10.0, step=1.0, step_duration_s=max(2.0, seconds / 10),
                                  ceiling=40.0)
    return trial


def run(args: argparse.Namespace) -> dict:
    if getattr(args, "load", False):
        return run_load(args)
    rate = float(args.rate)
    if not 100.0 <= rate <= 2000.0:
        raise SystemExit("--rate must be between 100 and 2000 Hz")
    seconds = float(args.seconds)
    period = 1.0 / rate
    sink = _BusySink()
    client = StationClient(ControlConfig(period_s=period, speed=1.0,
                                         settings={"stimulator": "virtual", "force_sensor": "virtual",
                                                   "virtual_participant": "paper"}),
                           sinks=[sink]).start()
    stop = threading.Event()
    load_counter = [0]
    loader = threading.Thread(target=_load, args=(stop, load_counter), daemon=True)
    try:
        client.open_session("bench", "virtual", "paper")
        n = 0
        _start_stimulating(client, n, seconds)
        time.sleep(0.6)                                  # past the rest check: stimulating
        client.reset_loop_stats()
        if not args.no_load:
            loader.start()
        latencies: list[float] = []

        def estop_once() -> None:
            mark = len(client.events)
            client.estop("bench")
            e = client.wait_for_event("estop_latency", since=mark, timeout_s=5.0)
            if e is not None and e.get("latency_s") is not None:
                latencies.append(float(e["latency_s"]))
            client.release_estop("bench")

        t_end = time.perf_counter() + seconds
        next_estop = time.perf_counter() + args.estop_every
        while time.perf_counter() < t_end:
            time.sleep(0.05)
            if time.perf_counter() >= next_estop and time.perf_counter() < t_end - 1.0:
                estop_once()
                n += 1
                _start_stimulating(client, n, seconds)
                next_estop = time.perf_counter() + args.estop_every
        status = client.refresh_status()
        if not latencies:  # a short run still measures one e-stop (after the lateness figures)
            estop_once()
    finally:
        stop.set()
        if loader.is_alive():
            loader.join(2.0)
        client.shutdown()
    loop = status["loop"]
    lat = np.array(latencies) * 1e3
    return {
        "rate_hz": rate, "seconds": seconds, "ticks": loop["ticks"],
        "lateness_ms": {k: loop["lateness_ms"][k] for k in ("p50", "p99", "max")},
        "overruns": loop["overruns"],
        "estop_latency_ms": ({"p50": round(float(np.percentile(lat, 50)), 3),
                              "p99": round(float(np.percentile(lat, 99)), 3),
                              "max": round(float(lat.max()), 3)} if lat.size else None),
        "estops": int(lat.size),
        "samples_received": sink.samples,
        "dropped_batches": status["bus"]["dropped_batches"],
        "realtime": status["loop"].get("realtime"),
        "load": not args.no_load,
        "load_iterations": load_counter[0],
    }


def format_text(result: dict) -> str:
    if "arms" in result:
        return format_load(result)
    lat = result["lateness_ms"]
    e = result["estop_latency_ms"] or {}
    return (f"control loop at {result['rate_hz']:g} Hz for {result['seconds']:g} s "
            f"({'under load' if result['load'] else 'idle caller'}), {result['ticks']} ticks\n"
            f"  lateness p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max {lat['max']:.3f} ms; "
            f"overruns {result['overruns']}\n"
            f"  e-stop latency p50 {e.get('p50', float('nan')):.3f} ms, "
            f"p99 {e.get('p99', float('nan')):.3f} ms ({result['estops']} e-stops)\n"
            f"  samples received {result['samples_received']}, dropped batches {result['dropped_batches']}, "
            f"realtime {result['realtime']}")


# ------------------------------------------------------------------------------------------------------
# ``--load``: whole sessions at real time on a station under its ordinary load (issue 11, finding 9).

CHROMIUM = "/usr/bin/chromium"
#: This machine's network is closed: nothing the browser would fetch by itself.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
BENCH_USER = ("bench", "bench-password-load")
CHECKLIST = ("contraindications", "consent", "electrode_placement")
#: The tracking trial: the paper's sine (15 N peak, 8 s period).
TRACKING_REFERENCE = {"kind": "sine", "amplitude": 15.0, "period_s": 8.0}
#: RehaStim2 pulse width (us) to the emulated participant's intensity (%), devices.emulators.coupling.
SERIAL_TO_PERCENT = 0.2
PERIOD_S = 0.01
_GAP_LINE = re.compile(r"sensor: ([\d.]+) ms between two writes \(monotonic ([\d.]+)\)")


def _env(src: Path | None) -> dict[str, str]:
    """A station's environment: no FESDASH_ setting from outside, numpy on one thread, and ``src`` (a
    source tree) ahead of the installed package."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FESDASH_")}
    env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    if src is not None:
        env["PYTHONPATH"] = str(src / "backend")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _login(base: str) -> Any:
    import httpx

    c = httpx.Client(base_url=base, timeout=60)
    r = c.post("/api/auth/login", json={"username": BENCH_USER[0], "password": BENCH_USER[1]})
    r.raise_for_status()
    c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return c


class _Station:
    """One station: the emulated RehaStim2 and line force sensor (their own process, as
    ``python -m fesdash.devices.emulators`` runs them: the same emulators for every arm, they stand in for
    hardware) and a ``fesdash serve`` on them with its own scratch data directory, run from ``src`` (a
    source tree: the code being compared) or the installed package."""

    def __init__(self, root: Path, label: str, src: Path | None, host: str = "127.0.0.1") -> None:
        self.label = label
        self.host = host     # one loopback address per station: the browser keeps one log-in cookie each
        self.dir = root / re.sub(r"[^A-Za-z0-9_.-]", "_", label)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.env = _env(src)
        self.env.update(FESDASH_DATA_DIR=str(self.dir / "data"), FESDASH_VIRTUAL_SPEED="1",
                        FESDASH_CONTROL_PERIOD_S=str(PERIOD_S))
        self.database_url = f"sqlite:///{self.dir / 'data' / 'fesdash.sqlite3'}"
        self.env["FESDASH_DATABASE_URL"] = self.database_url
        self.emulator: subprocess.Popen | None = None
        self.server: subprocess.Popen | None = None
        self.client: Any = None
        self.base = ""
        self.participant_id = 0
        self.models: dict[str, int] = {}     # device -> the id of its one model row
        self.emu_log = self.dir / "emulators.log"

    def _cli(self, *argv: str, stdin: str | None = None) -> None:
        subprocess.run([sys.executable, "-m", "fesdash.cli", *argv], env=self.env, input=stdin, text=True,
                       check=True, capture_output=True, timeout=300)

    def start(self) -> _Station:
        with open(self.emu_log, "w") as log:
            self.emulator = subprocess.Popen(
                [sys.executable, "-m", "fesdash.devices.emulators", "--stimulator", "sciencemode2",
                 "--participant", "paper"], env=_env(None), stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        specs = None
        while specs is None:
            for line in self.emu_log.read_text().splitlines():
                if line.startswith("run: fesdash serve"):
                    words = line.split()
                    specs = words[words.index("--stimulator") + 1], words[words.index("--sensor") + 1]
            if specs is None:
                if self.emulator.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the emulators did not start:\n{self.emu_log.read_text()[-2000:]}")
                time.sleep(0.1)
        self.env.update(FESDASH_STIMULATOR=specs[0], FESDASH_FORCE_SENSOR=specs[1])
        self._cli("db", "upgrade")
        self._cli("user", "create", BENCH_USER[0], "--role", "admin", "--password-stdin",
                  stdin=BENCH_USER[1] + "\n")
        for attempt in range(5):   # a loaded machine can keep the control process from answering in time
            if self._serve(attempt):
                break
        else:
            self.stop()
            raise RuntimeError(f"no control process after 5 starts:\n{self._log_tail()}")
        self.client = _login(self.base)
        r = self.client.post("/api/participants", json={"code": "LOAD-1"})
        r.raise_for_status()
        self.participant_id = r.json()["id"]
        return self

    def _log_tail(self) -> str:
        return (self.dir / "serve.log").read_text()[-3000:]

    def _serve(self, attempt: int) -> bool:
        """Start ``fesdash serve``; True once its control process runs."""
        import httpx

        if self.server is not None and self.server.poll() is None:
            self.server.terminate()
            self.server.wait(30)
        port = _free_port()
        self.base = f"http://{self.host}:{port}"
        with open(self.dir / "serve.log", "a") as log:
            log.write(f"--- start {attempt + 1}\n")
            log.flush()
            self.server = subprocess.Popen(
                [sys.executable, "-m", "fesdash.cli", "serve", "--host", self.host, "--port", str(port)],
                env=self.env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and self.server.poll() is None:
            try:
                if httpx.get(f"{self.base}/api/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        else:
            return False
        c = _login(self.base)
        try:
            while time.monotonic() < deadline:
                if c.get("/api/runtime").json().get("running"):
                    return True
                if "station failed to start" in self._log_tail().rsplit(f"--- start {attempt + 1}", 1)[-1]:
                    return False
                time.sleep(0.5)
            return False
        finally:
            c.close()

    def give_model(self, session_id: int, device: str, model: dict) -> None:
        """The session's identified model, as the web process stores it after an identification (computed
        by the bench instead of the 92 s experiment). One row per station and device, moved to each new
        session: the station designs the controller once per model (seconds of tuning), not per session."""
        from sqlalchemy import update

        from fesdash.store.engine import make_engine, make_session_factory
        from fesdash.store.models import IdentifiedModel
        from fesdash.store.repositories import participants

        engine = make_engine(self.database_url)
        try:
            with make_session_factory(engine)() as db:
                if device in self.models:
                    db.execute(update(IdentifiedModel).where(IdentifiedModel.id == self.models[device])
                               .values(session_id=session_id))
                else:
                    row = participants.add_model(db, self.participant_id, session_id, None, "full", model,
                                                 {"source": "fesdash bench loop --load (computed)"})
                    self.models[device] = row.id
                db.commit()
        finally:
            engine.dispose()

    def sensor_gaps(self, t0: float, t1: float) -> list[float]:
        """The emulated sensor's late writes (ms) between two ``perf_counter`` times (CLOCK_MONOTONIC in
        every process): the firmware stand-in itself late, which is not the host's doing."""
        out = []
        with contextlib.suppress(OSError):
            for m in _GAP_LINE.finditer(self.emu_log.read_text()):
                if t0 <= float(m.group(2)) <= t1:
                    out.append(float(m.group(1)))
        return out

    def stop(self) -> None:
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close()
        for proc in (self.server, self.emulator):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10)

    def emulator_report(self) -> str:
        with contextlib.suppress(OSError):
            lines = [x for x in self.emu_log.read_text().splitlines() if x.startswith("sensor writes")]
            return lines[-1] if lines else ""
        return ""


class _Browser(threading.Thread):
    """A clinician's browser: headless Chromium (Debian's, a fresh profile) on the live screen of the
    session that runs, driven by Playwright."""

    def __init__(self, profile: Path) -> None:
        super().__init__(daemon=True, name="bench-browser")
        self.profile = profile
        self.todo: queue.Queue = queue.Queue()
        self.error: str | None = None
        self.screens = 0
        self.ready = threading.Event()

    def goto(self, base: str, session_id: int | None) -> None:
        self.todo.put((base, session_id))

    def close(self) -> None:
        self.todo.put(None)
        self.join(30)

    def run(self) -> None:
        try:
            from playwright.sync_api import sync_playwright

            with sync_playwright() as pw:
                ctx = pw.chromium.launch_persistent_context(
                    str(self.profile), executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True,
                    viewport={"width": 1280, "height": 800})
                ctx.set_default_timeout(30_000)
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                self.ready.set()
                logged_in: set[str] = set()
                while True:
                    try:
                        item = self.todo.get_nowait()
                    except queue.Empty:
                        page.wait_for_timeout(250)   # the page runs meanwhile; Playwright's events are read
                        continue
                    if item is None:
                        break
                    base, session_id = item
                    if base not in logged_in:
                        page.goto(f"{base}/#/login")
                        page.get_by_label("User name").fill(BENCH_USER[0])
                        page.get_by_label("Password").fill(BENCH_USER[1])
                        page.get_by_role("button", name="Log in").click()
                        page.get_by_text(f"Logged in: {BENCH_USER[0]}").wait_for()
                        logged_in.add(base)
                    if session_id is not None:
                        page.goto(f"{base}/#/sessions/{session_id}")
                        page.get_by_role("heading", name=f"Session #{session_id}").wait_for()
                        self.screens += 1
                ctx.close()
        except Exception as exc:  # reported in the result: figures without the browser are not this load
            self.error = f"{type(exc).__name__}: {exc}"
            self.ready.set()


class _ApiStream(threading.Thread):
    """A stream of API requests, as other screens and scripts make them: the station's state, the trial
    list, the session; one after the other, 50 ms apart."""

    def __init__(self) -> None:
        super().__init__(daemon=True, name="bench-api-stream")
        self.target: tuple[str, int | None] | None = None
        self.requests = 0
        self.errors = 0
        self.stop = threading.Event()

    def run(self) -> None:
        clients: dict[str, Any] = {}
        while not self.stop.is_set():
            target = self.target
            if target is None:
                time.sleep(0.05)
                continue
            try:
                client = clients.get(target[0]) or clients.setdefault(target[0], _login(target[0]))
                paths = ["/api/runtime", "/api/trials?limit=100"]
                if target[1] is not None:
                    paths.append(f"/api/sessions/{target[1]}")
                for path in paths:
                    client.get(path).raise_for_status()
                    self.requests += 1
                    time.sleep(0.05)
            except Exception:
                self.errors += 1
                clients.pop(target[0], None)
                time.sleep(0.2)
        for client in clients.values():
            client.close()


class _RealTimeNeighbours(threading.Thread):
    """Once a second: user processes at SCHED_FIFO/RR priority 10 or more other than the stations' own
    control processes (another station on the same machine, e.g. another engineer's test run). On the
    loop's core they hold it up at equal priority, which no setting of ours can prevent."""

    def __init__(self) -> None:
        super().__init__(daemon=True, name="bench-rt-neighbours")
        self.own: set[int] = set()
        self.samples: list[tuple[float, int]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.wait(1.0):
            count = 0
            for pid in os.listdir("/proc"):
                if not pid.isdigit() or int(pid) in self.own:
                    continue
                try:
                    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                ppid, rt_priority, policy = int(fields[1]), int(fields[37]), int(fields[38])
                if ppid != 2 and int(pid) != 2 and policy in (1, 2) and rt_priority >= 10:
                    count += 1
            self.samples.append((time.perf_counter(), count))

    def during(self, t0: float, t1: float) -> int:
        return max((n for t, n in self.samples if t0 <= t <= t1), default=0)


class _Load:
    """The station's ordinary load, made by the benchmark itself: a browser on the live screen, busy
    processes at normal priority, a stream of API requests."""

    def __init__(self, root: Path, browser: bool = True, busy: int = 1) -> None:
        self.browser = _Browser(root / "chromium-profile") if browser else None
        self.api = _ApiStream()
        self.neighbours = _RealTimeNeighbours()
        self.busy_n = busy
        self.busy: list[subprocess.Popen] = []

    def __enter__(self) -> _Load:
        for _ in range(self.busy_n):
            self.busy.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
        self.api.start()
        self.neighbours.start()
        if self.browser is not None:
            self.browser.start()
            self.browser.ready.wait(120)
        return self

    def watch(self, base: str, session_id: int | None) -> None:
        self.api.target = (base, session_id)
        if self.browser is not None:
            self.browser.goto(base, session_id)

    def __exit__(self, *exc: object) -> None:
        self.api.stop.set()
        self.neighbours.stop.set()
        if self.browser is not None:
            self.browser.close()
        for p in self.busy:
            p.kill()
            p.wait(10)
        self.api.join(10)

    def describe(self) -> dict:
        return {"browser": None if self.browser is None else
                {"live_screens_opened": self.browser.screens, "error": self.browser.error},
                "busy_processes": self.busy_n, "api_requests": self.api.requests,
                "api_errors": self.api.errors}


_MODELS: dict[tuple[str, float], dict] = {}


def _model_for(device: str, tolerated_max: float) -> dict:
    """The model an identification would give on this session's participant: the paper preset played
    through ``identification_experiment`` up to ``tolerated_max`` (device units) and ``identify()``."""
    key = (device, round(tolerated_max, 6))
    if key not in _MODELS:
        from fesdash.devices.participants import load_participant
        from fesdash.science.identification import identification_experiment, identify
        from fesdash.science.participant import SimulatedParticipant

        scale = 1.0 if device == "virtual" else SERIAL_TO_PERCENT
        u = np.asarray(identification_experiment(tolerated_max, PERIOD_S), dtype=float)
        sim = SimulatedParticipant(load_participant("paper"), PERIOD_S, seed=1)
        force = np.fromiter((sim.step(float(x) * scale).force_n for x in u), dtype=float, count=u.size)
        _MODELS[key] = identify(u, force, PERIOD_S).model.to_json()
    return _MODELS[key]


def _station_status(c: Any) -> dict:
    return c.get("/api/runtime").json().get("station") or {}


def _wait_trial(c: Any, trial_id: int, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        t = c.get(f"/api/trials/{trial_id}").json()
        if t["status"] not in ("running", "pending"):
            return t
        time.sleep(0.25)
    return {"status": "timeout", "reason": f"not finished within {timeout_s:g} s"}


def _procedure_figures(trial: dict, seconds: float) -> dict:
    loop = (trial.get("result") or {}).get("loop") or {}
    return {"status": trial.get("status"), "reason": trial.get("reason"), "seconds": round(seconds, 1),
            "ticks": loop.get("ticks"), "overruns": loop.get("overruns"),
            "lateness_max_ms": (loop.get("lateness_ms") or {}).get("max")}


def _steal_ms(cpu: int) -> float:
    """Time the hypervisor ran something else while this virtual CPU wanted to run (/proc/stat)."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith(f"cpu{cpu} "):
                return int(line.split()[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    return 0.0


def _run_session(st: _Station, device: str, load: _Load, tracking_s: float) -> dict:
    c = st.client
    out: dict[str, Any] = {"device": device, "fault": None}
    loop_cpu = (os.cpu_count() or 1) - 1      # the loop pins itself to the last core (runtime.loop)
    steal0 = _steal_ms(loop_cpu)
    t_begin = time.perf_counter()
    body: dict[str, Any] = {"participant_id": st.participant_id, "device": device}
    if device == "virtual":
        body["virtual_participant"] = "paper"
    r = c.post("/api/sessions", json=body)
    r.raise_for_status()
    sid = r.json()["id"]
    out["session_id"] = sid
    load.watch(st.base, sid)
    c.post(f"/api/sessions/{sid}/checklist",
           json={"confirmed": True, "items": {k: True for k in CHECKLIST}}).raise_for_status()
    deadline = time.monotonic() + 20
    while True:   # the RehaStim2 handshake (Init every 500 ms) completes on the first ticks
        status = _station_status(c)
        if status.get("state") == "idle" and not status.get("input_problem"):
            break
        if time.monotonic() > deadline:
            out["fault"] = f"station not ready: {status.get('input_problem') or status.get('state')}"
            break
        time.sleep(0.1)
    if out["fault"] is None:
        _procedures(st, sid, device, status, tracking_s, out)
    deadline = time.monotonic() + 10
    while _station_status(c).get("state") not in ("idle", "fault", "estop") and time.monotonic() < deadline:
        time.sleep(0.1)
    if _station_status(c).get("state") in ("fault", "estop"):
        c.post("/api/estop/release")
    c.post(f"/api/sessions/{sid}/close")
    t_end = time.perf_counter()
    gaps = st.sensor_gaps(t_begin, t_end)
    out["emulated_sensor_late_writes"] = len(gaps)
    out["emulated_sensor_longest_gap_ms"] = round(max(gaps), 1) if gaps else None
    out["realtime_neighbours"] = load.neighbours.during(t_begin, t_end)
    out["loop_core_steal_ms"] = round(_steal_ms(loop_cpu) - steal0, 1)
    out["seconds"] = round(t_end - t_begin, 1)
    return out


def _procedures(st: _Station, sid: int, device: str, status: dict, tracking_s: float, out: dict) -> None:
    """The max-voltage test, then (with a model given to the session) the tracking trial."""
    c = st.client
    time.sleep(1.0)  # the live screen is up and streaming before anything is stimulated
    c.post(f"/api/sessions/{sid}/tare").raise_for_status()
    device_max = float(status["limits"]["device_max"])
    t0 = time.perf_counter()
    r = c.post(f"/api/sessions/{sid}/max-voltage-test",
               json={"start": 0.5 * device_max, "step": 0.1 * device_max, "step_duration_s": 2.0})
    r.raise_for_status()
    mvt = _wait_trial(c, r.json()["trial_id"], 120)
    out["max_voltage_test"] = _procedure_figures(mvt, time.perf_counter() - t0)
    tolerated = (mvt.get("result") or {}).get("tolerated_max")
    status = _station_status(c)
    if status.get("fault_reason") is None and mvt["status"] == "completed" and tolerated:
        st.give_model(sid, device, _model_for(device, float(tolerated)))
        t0 = time.perf_counter()
        r = c.post(f"/api/sessions/{sid}/tracking", timeout=900,
                   json={"controller": "hybrid-adrc", "reference": TRACKING_REFERENCE,
                         "duration_s": tracking_s})
        r.raise_for_status()
        out["design_s"] = round(time.perf_counter() - t0, 1)
        t0 = time.perf_counter()
        trial = _wait_trial(c, r.json()["trial_id"], tracking_s + 120)
        out["tracking"] = _procedure_figures(trial, time.perf_counter() - t0)
        out["tracking_mean_abs_error_n"] = (trial.get("metrics") or {}).get("mean")
        status = _station_status(c)
    elif status.get("fault_reason") is None:
        out["skipped"] = f"max-voltage test {mvt['status']}: {mvt.get('reason')}"
    out["fault"] = status.get("fault_reason")
    out["realtime"] = (status.get("loop") or {}).get("realtime")


def _git_tree(rev: str, root: Path) -> Path:
    """The repository's server code at ``rev``, unpacked for a station to run from (the repository of this
    file, or else the one the command runs in)."""
    repo = next((c for c in (Path(__file__).resolve().parents[3], Path.cwd())
                 if subprocess.run(["git", "-C", str(c), "rev-parse", "--git-dir"],
                                   capture_output=True).returncode == 0), Path.cwd())
    dest = root / f"src-{re.sub(r'[^A-Za-z0-9_.-]', '_', rev)}"
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(repo), "archive", rev, "backend", "frontend", "alembic",
                              "alembic.ini"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def machine() -> dict:
    """What the figures were measured on."""
    cpu = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {"nproc": os.cpu_count(), "cpu": cpu, "kernel": platform.release(),
            "python": platform.python_version(), "load_average": [round(x, 2) for x in os.getloadavg()]}


def _control_pids() -> set[int]:
    """The stations' control processes (spawned children of their servers) are not neighbours."""
    out = set()
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            with contextlib.suppress(OSError):
                if b"multiprocessing.spawn" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    out.add(int(pid))
    return out


def _summary(rows: list[dict]) -> dict:
    faults = [r for r in rows if r["fault"]]
    lat = [p["lateness_max_ms"] for r in rows for p in (r.get("max_voltage_test"), r.get("tracking"))
           if p and p.get("lateness_max_ms") is not None]
    return {
        "sessions": len(rows),
        "faults": len(faults),
        "faults_virtual": sum(1 for r in faults if r["device"] == "virtual"),
        "faults_serial": sum(1 for r in faults if r["device"] == "serial"),
        "fault_reasons": [f"{r['device']} #{r.get('session_id')}: {r['fault']} (emulated sensor's longest "
                          f"gap {r.get('emulated_sensor_longest_gap_ms')} ms, real-time neighbours "
                          f"{r.get('realtime_neighbours')}, the loop core's steal "
                          f"{r.get('loop_core_steal_ms')} ms)" for r in faults],
        "tracking_completed": sum(1 for r in rows if (r.get("tracking") or {}).get("status") == "completed"),
        "procedure_lateness_max_ms": {"median": round(float(np.median(lat)), 3) if lat else None,
                                      "max": round(float(max(lat)), 3) if lat else None},
        "sessions_with_realtime_neighbours": sum(1 for r in rows if r.get("realtime_neighbours")),
        "sessions_with_emulated_sensor_late": sum(1 for r in rows if r.get("emulated_sensor_late_writes")),
        "realtime": next((r["realtime"] for r in reversed(rows) if r.get("realtime")), None),
    }


def run_load(args: argparse.Namespace) -> dict:
    n = int(args.sessions)
    if n < 1:
        raise ValueError("--sessions must be at least 1")
    tracking_s = float(args.tracking_s)
    if not tracking_s > 0:
        raise ValueError("--tracking-s must be positive")
    root = Path(tempfile.mkdtemp(prefix="fesdash-bench-load-"))
    arms: list[tuple[str, Path | None]] = [("this tree", None)]
    if args.compare:
        arms.append((f"git {args.compare}", _git_tree(args.compare, root)))
    plan = ["virtual" if i % 2 == 0 else "serial" for i in range(n)]
    results: dict[str, list[dict]] = {label: [] for label, _ in arms}
    t_start = time.perf_counter()
    machine_before = machine()
    stations: dict[str, _Station] = {}
    try:
        # every station up before the load and before any measurement: the control process imports for
        # seconds at normal priority, and the web process gives it 10 s to answer
        for i, (label, src) in enumerate(arms):
            stations[label] = _Station(root, label, src, host=f"127.0.0.{i + 1}")
            stations[label].start()
        with _Load(root, browser=not args.no_browser, busy=args.busy) as load:
            time.sleep(2.0)
            load.neighbours.own = _control_pids()
            for i, device in enumerate(plan):
                for label, _ in arms:   # each session on every arm in turn: the same load for both
                    res = _run_session(stations[label], device, load, tracking_s)
                    results[label].append(res)
                    if not args.json:
                        print(f"[{time.perf_counter() - t_start:7.1f} s] {label}: {device} session {i + 1}: "
                              f"fault {res['fault']}", file=sys.stderr, flush=True)
            load_figures = load.describe()
    finally:
        for st in stations.values():
            st.stop()
    out: dict[str, Any] = {
        "sessions": n, "tracking_s": tracking_s, "machine": machine_before,
        "load_average_after": [round(x, 2) for x in os.getloadavg()], "load": load_figures,
        "seconds": round(time.perf_counter() - t_start, 1),
        "command": "fesdash bench loop --load" + (f" --sessions {n}" if n != 20 else "")
                   + (f" --compare {args.compare}" if args.compare else ""),
        "arms": {}}
    for label, _ in arms:
        out["arms"][label] = {**_summary(results[label]), "emulators": stations[label].emulator_report(),
                              "session_rows": results[label]}
    if args.keep:
        out["scratch"] = str(root)
    else:
        shutil.rmtree(root, ignore_errors=True)
    return out


def format_load(result: dict) -> str:
    m = result["machine"]
    lines = [f"{result['sessions']} sessions per arm (half virtual, half on the emulated serial devices), "
             f"each a max-voltage test and a {result['tracking_s']:g} s tracking trial, at real time, under "
             f"load; {result['seconds']:g} s in all",
             f"  machine: {m['nproc']} x {m['cpu']}, kernel {m['kernel']}, load average {m['load_average']} "
             f"before, {result['load_average_after']} after",
             f"  load: {result['load']}"]
    for label, arm in result["arms"].items():
        lat = arm["procedure_lateness_max_ms"]
        lines.append(f"  {label}: {arm['faults']} faults in {arm['sessions']} sessions "
                     f"({arm['faults_virtual']} virtual, {arm['faults_serial']} serial), "
                     f"{arm['tracking_completed']} tracking trials completed; longest tick lateness per "
                     f"procedure: median {lat['median']} ms, max {lat['max']} ms")
        lines.append(f"    sessions with another real-time process on the machine: "
                     f"{arm['sessions_with_realtime_neighbours']}; with the emulated sensor itself late: "
                     f"{arm['sessions_with_emulated_sensor_late']}; {arm['emulators']}")
        lines.append(f"    realtime: {arm['realtime']}")
        for reason in arm["fault_reasons"]:
            lines.append(f"    fault: {reason}")
    return "\n".join(lines)
