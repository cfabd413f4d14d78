"""Identification of every preset from a simulated session: recovered vs true parameters, fit, time.

Each preset plays ``identification_experiment`` (steps of 55/75/95 % of the tolerated maximum with rests,
then the sine sweep; about 92 s at 100 Hz) on its simulated participant and is identified by
``science.identification.identify``. ``--condition file`` (default) uses the preset files as they are (the
paper's input disturbance, 0.15 x the tolerated maximum, and 0.05 N of sensor noise); ``clean`` uses
0.1 N of sensor noise and no input disturbance (issue 3's accuracy case). The true ``f_max`` compared with
is the largest force within the tolerated range. Compute time is the wall time of ``identify`` alone; the
whole run (simulation included) must stay under 10 s. Also times the model's per-tick fast paths.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import timeit
from typing import Any

import numpy as np

PERIOD_S = 0.01
TOTAL_BUDGET_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--condition", choices=("file", "clean"), default="file",
                        help="noise as in the preset files (default) or 0.1 N sensor noise only")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first preset's session (+1 each)")
    parser.add_argument("--preset", action="append", help="only these presets (repeatable)")
    parser.add_argument("--no-fast-paths", action="store_true", help="skip the per-call timings")


def _relative(found: float, true: float) -> float:
    return round((found - true) / true, 4) if true else float("nan")


def _one(name: str, condition: str, seed: int) -> dict[str, Any]:
    from fesdash.devices.participants import load_participant
    from fesdash.science.identification import identification_experiment, identify
    from fesdash.science.participant import SimulatedParticipant

    spec = load_participant(name)
    if condition == "clean":
        spec = spec.replace(input_noise_std=0.0, sensor_noise_std=0.1)
    u = identification_experiment(spec.tolerated_max, PERIOD_S)
    sp = SimulatedParticipant(spec, PERIOD_S, seed=seed)
    y = np.array([sp.step(x).force_n for x in u.tolist()])
    t0 = time.perf_counter()
    result = identify(u, y, PERIOD_S)
    compute_s = time.perf_counter() - t0
    true, found = spec.model, result.model
    f_true = true.irc.force_scalar(min(true.irc.t_max, spec.tolerated_max))
    row = next(r for r in result.fit_table if r.order == result.order)
    return {
        "true": {"tau_s": true.tau_s, "a1": true.lad.a1, "a0": true.lad.a0, "f_max_n": round(f_true, 3),
                 "t_min": round(true.irc.t_min, 2)},
        "found": {"tau_s": round(found.tau_s, 4), "tau_paper_rule_s": result.tau_paper_rule_s,
                  "a1": round(found.lad.a1, 4), "a0": round(found.lad.a0, 4),
                  "f_max_n": round(found.irc.f_max_n, 3), "t_min": round(found.irc.t_min, 2),
                  "order": result.order},
        "error": {"tau_ms": round(1e3 * (found.tau_s - true.tau_s), 1),
                  "a1_rel": _relative(found.lad.a1, true.lad.a1),
                  "a0_rel": _relative(found.lad.a0, true.lad.a0),
                  "f_max_rel": _relative(found.irc.f_max_n, f_true)},
        "adj_r2": round(row.adj_r2, 5),
        "fit_percent_validation": round(result.fit_percent, 2),
        "samples": int(u.size),
        "compute_s": round(compute_s, 3),
    }


def _fast_paths_us() -> dict[str, float]:
    from fesdash.devices.participants import load_participant
    from fesdash.science.participant import SimulatedParticipant
    from fesdash.science.plant import Plant

    spec = load_participant("paper")
    irc = spec.model.irc
    plant = Plant(spec.model, PERIOD_S)
    participant = SimulatedParticipant(spec, PERIOD_S, seed=0)
    calls = {
        "irc.force_scalar": lambda: irc.force_scalar(55.0),
        "irc.inverse_scalar": lambda: irc.inverse_scalar(13.3),
        "irc.inverse_scalar_flat_stretch": lambda: irc.inverse_scalar(1.41),
        "Plant.step": lambda: plant.step(55.0),
        "SimulatedParticipant.step": lambda: participant.step(55.0),
    }
    n = 20000
    out = {}
    for name, fn in calls.items():
        runs = timeit.repeat(fn, number=n, repeat=7)
        out[name] = round(statistics.median(runs) / n * 1e6, 3)
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesdash.devices.participants import preset_names

    condition = getattr(args, "condition", "file")
    seed = int(getattr(args, "seed", 0))
    names = getattr(args, "preset", None) or preset_names()
    t0 = time.perf_counter()
    presets = {name: _one(name, condition, seed + i) for i, name in enumerate(names)}
    total_s = time.perf_counter() - t0
    result: dict[str, Any] = {
        "condition": condition,
        "period_s": PERIOD_S,
        "presets": presets,
        "compute_s_median": round(statistics.median(p["compute_s"] for p in presets.values()), 3),
        "total_s": round(total_s, 2),
        "total_budget_s": TOTAL_BUDGET_S,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
    }
    if not getattr(args, "no_fast_paths", False):
        result["fast_paths_us_median"] = _fast_paths_us()
    return result


def format_text(result: dict[str, Any]) -> str:
    lines = [f"identification, condition {result['condition']}, h = {result['period_s']} s "
             f"({result['machine']})",
             f"{'preset':13s} {'tau ms true/found (rule)':>26s} {'a1 true/found':>15s} "
             f"{'a0 true/found':>15s} "
             f"{'f_max N true/found':>19s} {'q':>2s} {'adjR2':>7s} {'fit%':>6s} {'time s':>6s}"]
    for name, p in result["presets"].items():
        t, f = p["true"], p["found"]
        rule = "-" if f["tau_paper_rule_s"] is None else f"{1e3 * f['tau_paper_rule_s']:.0f}"
        lines.append(f"{name:13s} {1e3 * t['tau_s']:>9.0f}/{1e3 * f['tau_s']:<5.0f} ({rule:>4s})      "
                     f"{t['a1']:>6.3f}/{f['a1']:<6.3f}  {t['a0']:>6.3f}/{f['a0']:<6.3f}  "
                     f"{t['f_max_n']:>7.2f}/{f['f_max_n']:<7.2f}   {f['order']:>2d} {p['adj_r2']:>7.4f} "
                     f"{p['fit_percent_validation']:>6.1f} {p['compute_s']:>6.2f}")
    lines.append(f"identify() median {result['compute_s_median']:.2f} s; whole run {result['total_s']:.2f} s "
                 f"(budget {result['total_budget_s']:.0f} s)")
    if "fast_paths_us_median" in result:
        lines.append("fast paths (us per call, median): " + ", ".join(
            f"{k} {v:.2f}" for k, v in result["fast_paths_us_median"].items()))
    return "\n".join(lines)
