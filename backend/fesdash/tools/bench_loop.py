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
import json
import os
import threading
import time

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
