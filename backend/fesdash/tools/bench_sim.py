"""Closed-loop simulation speed: CPU time of one 16 s, 100 Hz trial per controller, and of a tuning run.

``realtime_factor`` is simulated time over CPU time (``time.process_time``) for the sine 15 N / 8 s trial
(16 s, 1600 ticks) on the paper participant with its disturbance, the median of ``--repeats`` runs, for
``hybrid-adrc`` (the key ``realtime_factor``; the issue asks for at least 1000) and for every controller.
``tuning_s`` is the CPU and the wall time of one ``tune()`` per tunable controller on the paper
participant's model (the issue asks for under 60 s; the wall time grows with the machine's load, the CPU
time does not); ``--no-tuning`` skips it.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from typing import Any

from fesdash.science.closed_loop import simulate_trial
from fesdash.science.controllers import CONTROLLER_NAMES, make_controller
from fesdash.science.references import SineReference
from fesdash.science.tuning import PERTURBATIONS, TUNING_REFERENCES, tune

PERIOD_S = 0.01
DURATION_S = 16.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=15, help="trials per controller (median)")
    parser.add_argument("--no-tuning", action="store_true", help="skip the tuning timings")


def _trial_cpu_s(name: str, spec, repeats: int) -> list[float]:
    reference = SineReference(15.0, 8.0)
    times = []
    for i in range(repeats):
        controller = make_controller(name, PERIOD_S)
        t0 = time.process_time()
        simulate_trial(controller, reference, spec, DURATION_S, PERIOD_S, seed=i)
        times.append(time.process_time() - t0)
    return times


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesdash.devices.participants import load_participant

    spec = load_participant("paper")
    repeats = max(int(getattr(args, "repeats", 15)), 1)
    controllers = {}
    for name in CONTROLLER_NAMES:
        times = _trial_cpu_s(name, spec, repeats)
        med = statistics.median(times)
        controllers[name] = {"cpu_ms_median": round(med * 1e3, 3), "cpu_ms_min": round(min(times) * 1e3, 3),
                             "realtime_factor": round(DURATION_S / med, 1)}
    result: dict[str, Any] = {
        "trial": {"reference": "sine 15 N / 8 s", "duration_s": DURATION_S, "period_s": PERIOD_S,
                  "ticks": int(DURATION_S / PERIOD_S), "participant": "paper (with its disturbance)",
                  "repeats": repeats},
        "realtime_factor": controllers["hybrid-adrc"]["realtime_factor"],
        "target_realtime_factor": 1000,
        "controllers": controllers,
    }
    if not getattr(args, "no_tuning", False):
        tuning = {}
        for name in ("hybrid-adrc", "pid", "ladrc", "pid-plain"):
            t0, c0 = time.perf_counter(), time.process_time()
            res = tune(name, spec.model, PERIOD_S, tolerated_max=spec.tolerated_max)
            tuning[name] = {"wall_s": round(time.perf_counter() - t0, 2),
                            "cpu_s": round(time.process_time() - c0, 2), "evaluations": res.evaluations,
                            "trials": res.evaluations * len(PERTURBATIONS) * len(TUNING_REFERENCES),
                            "cost_n": round(res.cost_n, 4)}
        result["tuning_s"] = tuning
        result["target_tuning_s"] = 60
    result["machine"] = {"python": platform.python_version(), "processor": platform.processor() or "unknown",
                         "date": time.strftime("%Y-%m-%d", time.gmtime())}
    return result


def format_text(result: dict[str, Any]) -> str:
    lines = [f"one {result['trial']['duration_s']:g} s trial at {1 / result['trial']['period_s']:g} Hz "
             f"({result['trial']['reference']}, {result['trial']['participant']}), median of "
             f"{result['trial']['repeats']}:",
             f"{'controller':<20}{'CPU ms':>10}{'x real time':>14}"]
    for name, c in result["controllers"].items():
        lines.append(f"{name:<20}{c['cpu_ms_median']:>10.2f}{c['realtime_factor']:>14.0f}")
    lines.append(f"realtime_factor (hybrid-adrc): {result['realtime_factor']:.0f} (target >= 1000)")
    if "tuning_s" in result:
        lines.append("tuning on the paper participant's model (target < 60 s):")
        for name, t in result["tuning_s"].items():
            lines.append(f"  {name:<18}{t['cpu_s']:>7.1f} s CPU, {t['wall_s']:>7.1f} s wall, "
                         f"{t['evaluations']} candidates, {t['trials']} trials")
    return "\n".join(lines)
