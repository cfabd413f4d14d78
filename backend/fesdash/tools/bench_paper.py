"""The paper's simulation (Fig. 10) and its protocol on virtual participants, beside Tables 2 to 5.

1. ``fig10``: step 15 N and sine 15 N / 8 s on the paper participant with the input disturbance (std
   0.15 x the tolerated maximum, the harsh reading of MATH.md section 4) and 0.05 N of sensor noise,
   controllers designed on the true model (as the paper's simulation), every variant tuned by the same
   tuner with the same objective: with and without the options beyond the paper; mean over seeds.
2. ``sessions``: ``session-sim`` on the paper participant over seeds (controllers designed from the
   *identified* model) and on every preset (seed 0): Tables 2 and 3 (hybrid ADRC on "participants"),
   Tables 4 and 5 (PID against hybrid ADRC on one participant), and the issue's accuracy targets.
3. ``population``: at least 20 virtual participants drawn around the presets, fatigue on, each identified
   and both controllers designed from that identification: unstable runs, 95th percentiles of mean |e|,
   and which controller wins where.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

import numpy as np

#: The paper's experimental numbers (MATH.md section 4), for the side-by-side tables.
PAPER_TABLES = {
    "table2_step10_hybrid_adrc_six_participants": {
        "max": [0.63, 1.12],
        "mean": [0.15, 0.44],
        "mode": [0.02, 0.66],
        "std": [0.11, 0.33],
    },
    "table3_sine15_hybrid_adrc_six_participants": {
        "max": [2.46, 4.55],
        "mean": [0.96, 1.42],
        "mode": [0.05, 0.52],
        "std": [0.58, 0.91],
    },
    "table4_step_one_participant": {
        "pid": {"max": 3.057, "mean": 0.767, "mode": 0.064, "std": 0.704},
        "hybrid-adrc": {"max": 0.859, "mean": 0.150, "mode": 0.017, "std": 0.139},
    },
    "table5_sine_one_participant": {
        "pid": {"max": 4.55, "mean": 1.706, "mode": 0.654, "std": 1.27},
        "hybrid-adrc": {"max": 2.490, "mean": 0.957, "mode": 0.529, "std": 0.577},
    },
}
#: Variants of Fig. 10: label -> (controller, fixed parameters over its preset).
FIG10_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "hybrid-adrc-paper (published values)": ("hybrid-adrc-paper", {}),
    "hybrid-adrc-paper, linear-NLSEF reading": ("hybrid-adrc-paper", {"nlsef": "linear"}),
    "hybrid-adrc (options on: TD feedforward + preview)": ("hybrid-adrc", {}),
    "hybrid-adrc, options off": ("hybrid-adrc", {"derivative_feedforward": False, "preview": False}),
    "hybrid-adrc, feedforward only": ("hybrid-adrc", {"preview": False}),
    "ladrc": ("ladrc", {}),
    "ladrc + options": ("ladrc", {"derivative_feedforward": True, "preview": True}),
    "pid": ("pid", {}),
    "pid + options (preview, LAD-inverse feedforward)": (
        "pid",
        {"preview": True, "reference_feedforward": True},
    ),
    "pid-plain": ("pid-plain", {}),
}
TARGETS = {
    "step10_mean_n": 0.15,
    "step10_max_n": 0.8,
    "sine15_mean_n": 0.5,
    "population_p95_step_mean_n": 0.3,
    "population_p95_sine_mean_n": 0.8,
}
PERIOD_S = 0.01
STATS = ("max", "mean", "mode", "std", "rmse")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--seeds", type=int, default=5, help="seeds for fig10 and the paper sessions (0..N-1)"
    )
    parser.add_argument("--population", type=int, default=20, help="virtual participants in the population")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument(
        "--sections",
        default="fig10,sessions,population",
        help="comma-separated subset of fig10, sessions, population",
    )
    from fesdash.tools.session_sim import add_slew_argument

    add_slew_argument(parser)      # sessions and population go through the station gate's slew limit


# ------------------------------------------------------------------------------------------ population


def draw_population(n: int, seed: int = 0) -> list[tuple[str, dict[str, Any]]]:
    """``n`` participant files drawn around the presets (in turn): IRC gain x U(0.85, 1.2), LAD poles
    x U(0.8, 1.25), tau x U(0.8, 1.4), tolerated maximum +- 5 (at most 100), the input disturbance at 0.15 x
    that maximum, sensor noise 0.05 N, and fatigue on (rate U(0.01, 0.04) /s, recovery U(0.005, 0.02) /s,
    floor U(0.5, 0.7))."""
    from fesdash.devices.participants import preset_json, preset_names
    from fesdash.science.participant import ParticipantSpec

    names = preset_names()
    out = []
    for i in range(n):
        base_name = names[i % len(names)]
        rng = np.random.default_rng([seed, i])
        base = ParticipantSpec.from_json(preset_json(base_name))
        model = base.model
        irc = model.irc.scaled(float(rng.uniform(0.85, 1.2)))
        lad = model.lad.with_poles_scaled(float(rng.uniform(0.8, 1.25)))
        tau = model.tau_s * float(rng.uniform(0.8, 1.4))
        tolerated = round(float(min(100.0, base.tolerated_max + rng.uniform(-5.0, 5.0))), 2)
        d = {
            "irc": irc.to_json(),
            "lad": lad.to_json(),
            "tau": round(tau, 4),
            "tolerated_max": round(tolerated, 2),
            "input_noise_std": round(0.15 * tolerated, 3),
            "sensor_noise_std": 0.05,
            "fatigue": {
                "rate_per_s": round(float(rng.uniform(0.01, 0.04)), 4),
                "recovery_per_s": round(float(rng.uniform(0.005, 0.02)), 4),
                "floor": round(float(rng.uniform(0.5, 0.7)), 3),
            },
            "seed": i,
        }
        out.append((f"{base_name}#{i}", d))
    return out


# ------------------------------------------------------------------------------------------ workers


def _session_task(label: str, participant_json: dict, seed: int, slew_per_s: float | None) -> dict[str, Any]:
    """One session; an exception is reported (``error``) rather than ending the benchmark."""
    try:
        return _session(label, participant_json, seed, slew_per_s)
    except Exception as exc:  # noqa: BLE001  reported in the result, with the participant
        return {"label": label, "seed": seed, "error": f"{type(exc).__name__}: {exc}", "trials": [],
                "skipped": [], "tolerated_max": None, "identified_tau": None, "identified_f_max": None}


def _session(label: str, participant_json: dict, seed: int, slew_per_s: float | None) -> dict[str, Any]:
    from fesdash.science.participant import ParticipantSpec
    from fesdash.tools.session_sim import run_session

    t0 = time.perf_counter()
    outcome = run_session(
        ParticipantSpec.from_json(participant_json), seed, participant_json=participant_json,
        slew_per_s=slew_per_s,
    )
    trials = []
    for trial, run in zip(outcome.report["trials"], outcome.runs, strict=True):
        trials.append(
            {
                **trial,
                "stable": bool(run.stable),
                "activity_percent": round(run.activity_percent, 2),
                "fatigue_gain_end": round(float(run.fatigue_gain[-1]), 3),
            }
        )
    return {
        "label": label,
        "seed": seed,
        "tolerated_max": outcome.report["max_voltage_test"]["tolerated_max"],
        "identified_tau": outcome.report["identification"].get("tau"),
        "identified_f_max": outcome.report["identification"].get("irc", {}).get("f_max"),
        "trials": trials,
        "skipped": outcome.report["skipped"],
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def _fig10_task(label: str, seeds: int) -> dict[str, Any]:
    from fesdash.devices.participants import load_participant
    from fesdash.science.closed_loop import simulate_trial
    from fesdash.science.controllers import make_controller
    from fesdash.science.references import SineReference, StepReference
    from fesdash.science.tuning import design_parameters

    name, base = FIG10_VARIANTS[label]
    spec = load_participant("paper")
    t0 = time.perf_counter()
    params = design_parameters(name, spec.model, PERIOD_S, tolerated_max=spec.tolerated_max, base=base)
    out: dict[str, Any] = {
        "controller": name,
        "parameters": params,
        "design_s": round(time.perf_counter() - t0, 1),
    }
    for key, ref, duration in (
        ("step 15 N", StepReference(15.0), 7.0),
        ("sine 15 N / 8 s", SineReference(15.0, 8.0), 16.0),
    ):
        rows = []
        for seed in range(seeds):
            run = simulate_trial(make_controller(name, PERIOD_S, params), ref, spec, duration, PERIOD_S, seed)
            m = run.metrics
            rows.append([m.max, m.mean, m.mode, m.std, m.rmse, run.activity_percent, float(run.stable)])
        arr = np.array(rows)
        out[key] = {
            **{s: round(float(arr[:, i].mean()), 3) for i, s in enumerate(STATS)},
            "activity_percent": round(float(arr[:, 5].mean()), 2),
            "stable": bool(arr[:, 6].all()),
        }
    return out


def _pool(jobs: int):
    return ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) if jobs > 1 else None


def _map(pool, fn, arglists):
    if pool is None:
        return [fn(*a) for a in arglists]
    futures = [pool.submit(fn, *a) for a in arglists]
    return [f.result() for f in futures]


# ------------------------------------------------------------------------------------------ summaries


def _find(trials, controller, kind, amplitude):
    for t in trials:
        r = t["reference"]
        if t["controller"] == controller and r["kind"] == kind and r["amplitude"] == amplitude:
            return t["metrics"]
    return None


def _pick(m: dict | None) -> dict | None:
    return None if m is None else {s: m[s] for s in ("max", "mean", "mode", "std")}


def _sessions_summary(paper_runs: list[dict], preset_runs: list[dict]) -> dict[str, Any]:
    step = [_find(r["trials"], "hybrid-adrc", "step", 10) for r in paper_runs]
    sine = [_find(r["trials"], "hybrid-adrc", "sine", 15) for r in paper_runs]
    accuracy = {
        "seeds": [r["seed"] for r in paper_runs],
        "hybrid_adrc_step10_mean_n": [m["mean"] for m in step],
        "hybrid_adrc_step10_max_n": [m["max"] for m in step],
        "hybrid_adrc_sine15_mean_n": [m["mean"] for m in sine],
        "pid_step10_mean_n": [_find(r["trials"], "pid", "step", 10)["mean"] for r in paper_runs],
        "pid_sine15_mean_n": [_find(r["trials"], "pid", "sine", 15)["mean"] for r in paper_runs],
        "identified_tau_s": [r["identified_tau"] for r in paper_runs],
        "identified_f_max_n": [r["identified_f_max"] for r in paper_runs],
    }
    accuracy["met"] = {
        "step10_mean": max(accuracy["hybrid_adrc_step10_mean_n"]) <= TARGETS["step10_mean_n"],
        "step10_max": max(accuracy["hybrid_adrc_step10_max_n"]) <= TARGETS["step10_max_n"],
        "sine15_mean": max(accuracy["hybrid_adrc_sine15_mean_n"]) <= TARGETS["sine15_mean_n"],
    }
    seed0 = paper_runs[0]
    return {
        "accuracy_paper_participant": accuracy,
        "table2_step10_hybrid_adrc": {
            r["label"]: _pick(_find(r["trials"], "hybrid-adrc", "step", 10)) for r in preset_runs
        },
        "table3_sine15_hybrid_adrc": {
            r["label"]: _pick(_find(r["trials"], "hybrid-adrc", "sine", 15)) for r in preset_runs
        },
        "table4_step10_paper_participant": {
            c: _pick(_find(seed0["trials"], c, "step", 10)) for c in ("pid", "hybrid-adrc")
        },
        "table5_sine15_paper_participant": {
            c: _pick(_find(seed0["trials"], c, "sine", 15)) for c in ("pid", "hybrid-adrc")
        },
        "skipped": {r["label"]: r["skipped"] for r in preset_runs if r["skipped"]},
    }


def _population_summary(runs: list[dict]) -> dict[str, Any]:
    out: dict[str, Any] = {"n": len(runs), "fatigue": True, "controllers": {}}
    for c in ("hybrid-adrc", "pid"):
        steps = [
            t for r in runs for t in r["trials"] if t["controller"] == c and t["reference"]["kind"] == "step"
        ]
        sines = [
            t for r in runs for t in r["trials"] if t["controller"] == c and t["reference"]["kind"] == "sine"
        ]
        out["controllers"][c] = {
            "unstable_runs": sum(not t["stable"] for t in steps + sines),
            "runs": len(steps) + len(sines),
            "step_mean_n_p50": round(float(np.percentile([t["metrics"]["mean"] for t in steps], 50)), 3),
            "step_mean_n_p95": round(float(np.percentile([t["metrics"]["mean"] for t in steps], 95)), 3),
            "sine_mean_n_p50": round(float(np.percentile([t["metrics"]["mean"] for t in sines], 50)), 3),
            "sine_mean_n_p95": round(float(np.percentile([t["metrics"]["mean"] for t in sines], 95)), 3),
            "activity_percent_median": round(
                float(np.median([t["activity_percent"] for t in steps + sines])), 2
            ),
        }
    wins = {"hybrid-adrc": 0, "pid": 0}
    pid_wins = []
    for r in runs:
        for t in r["trials"]:
            if t["controller"] != "hybrid-adrc":
                continue
            other = _find(r["trials"], "pid", t["reference"]["kind"], t["reference"]["amplitude"])
            if other is None:
                continue
            if t["metrics"]["mean"] <= other["mean"]:
                wins["hybrid-adrc"] += 1
            else:
                wins["pid"] += 1
                ref = t["reference"]
                pid_wins.append(
                    f"{r['label']} {ref['kind']} {ref['amplitude']:g} N: pid {other['mean']:.3f} "
                    f"vs hybrid-adrc {t['metrics']['mean']:.3f}"
                )
    out["wins_by_mean_abs_error"] = wins
    out["where_pid_wins"] = pid_wins
    out["fatigue_gain_at_trial_end_median"] = round(
        float(np.median([t["fatigue_gain_end"] for r in runs for t in r["trials"]])), 3
    )
    a = out["controllers"]["hybrid-adrc"]
    out["met"] = {
        "no_unstable_run": a["unstable_runs"] == 0,
        "p95_step": a["step_mean_n_p95"] <= TARGETS["population_p95_step_mean_n"],
        "p95_sine": a["sine_mean_n_p95"] <= TARGETS["population_p95_sine_mean_n"],
        "no_session_failed": not any("error" in r for r in runs),
    }
    out["errors"] = {r["label"]: r["error"] for r in runs if "error" in r}
    out["unstable_runs"] = [
        f"{r['label']} {t['controller']} {t['reference']['kind']} {t['reference']['amplitude']:g} N: "
        f"mean |e| {t['metrics']['mean']:.3f}" for r in runs for t in r["trials"] if not t["stable"]]
    out["trials"] = {
        r["label"]: [[t["controller"], t["reference"]["kind"], t["reference"]["amplitude"],
                      t["metrics"]["mean"], t["metrics"]["max"], t["stable"]] for t in r["trials"]]
        for r in runs}
    out["participants"] = [
        {
            "label": r["label"],
            "tolerated_max": r["tolerated_max"],
            "identified_tau_s": r["identified_tau"],
            "identified_f_max_n": r["identified_f_max"],
            "skipped": len(r["skipped"]),
        }
        for r in runs
    ]
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    from fesdash.devices.participants import preset_json, preset_names

    seeds = max(int(getattr(args, "seeds", 5)), 1)
    population = max(int(getattr(args, "population", 20)), 0)
    sections = {s.strip() for s in str(getattr(args, "sections", "fig10,sessions,population")).split(",")}
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "disturbance": "input noise std 0.15 x tolerated maximum while stimulating (13.5 on the paper "
        "participant, the harsh reading of MATH.md section 4), sensor noise 0.05 N",
        "paper": PAPER_TABLES,
        "targets": TARGETS,
    }
    from fesdash.tools.session_sim import STATION_SLEW_PER_S, slew_from_args

    slew = slew_from_args(args) if hasattr(args, "slew_per_s") else STATION_SLEW_PER_S
    result["slew_per_s"] = slew
    pool = _pool(int(getattr(args, "jobs", 1)))
    try:
        if "fig10" in sections:
            labels = list(FIG10_VARIANTS)
            rows = _map(pool, _fig10_task, [(label, seeds) for label in labels])
            result["fig10"] = {
                "seeds": list(range(seeds)),
                "design": "true model (as the paper's simulation)",
                "variants": dict(zip(labels, rows, strict=True)),
            }
        if "sessions" in sections:
            paper = preset_json("paper")
            tasks = [("paper", paper, s, slew) for s in range(seeds)]
            tasks += [(name, preset_json(name), 0, slew) for name in preset_names() if name != "paper"]
            done = _map(pool, _session_task, tasks)
            result["sessions"] = _sessions_summary(done[:seeds], [done[0]] + done[seeds:])
        if "population" in sections and population:
            drawn = draw_population(population)
            done = _map(pool, _session_task, [(label, d, d["seed"], slew) for label, d in drawn])
            result["population"] = _population_summary(done)
    finally:
        if pool is not None:
            pool.shutdown()
    result["elapsed_s"] = round(time.perf_counter() - t0, 1)
    result["date"] = time.strftime("%Y-%m-%d", time.gmtime())
    return result


def _row(label: str, m: dict | None, width: int = 52) -> str:
    if m is None:
        return f"{label:<{width}}   (skipped)"
    return f"{label:<{width}}" + "".join(f"{m[s]:>8.3f}" for s in ("max", "mean", "mode", "std"))


def format_text(result: dict[str, Any]) -> str:
    head = f"{'':<52}{'max':>8}{'mean':>8}{'mode':>8}{'std':>8}"
    lines = [f"disturbance: {result['disturbance']}"]
    if "fig10" in result:
        f = result["fig10"]
        for key in ("step 15 N", "sine 15 N / 8 s"):
            lines += [
                "",
                f"Fig. 10, {key}, paper participant, designed on the true model, mean of seeds "
                f"{f['seeds'][0]}..{f['seeds'][-1]}  (activity %, stable)",
                head,
            ]
            for label, v in f["variants"].items():
                m = v[key]
                lines.append(
                    _row(label, m) + f"{m['activity_percent']:>8.1f}  {'ok' if m['stable'] else 'UNSTABLE'}"
                )
    if "sessions" in result:
        s = result["sessions"]
        a = s["accuracy_paper_participant"]
        lines += [
            "",
            f"session-sim --participant paper, designed from the identified model, seeds {a['seeds']}:",
            f"  hybrid-adrc step 10 N mean |e| {a['hybrid_adrc_step10_mean_n']} (target <= 0.15)",
            f"  hybrid-adrc step 10 N max |e|  {a['hybrid_adrc_step10_max_n']} (target <= 0.8)",
            f"  hybrid-adrc sine 15 N mean |e| {a['hybrid_adrc_sine15_mean_n']} (target <= 0.5)",
            f"  pid step 10 N mean |e| {a['pid_step10_mean_n']}",
            f"  pid sine 15 N mean |e| {a['pid_sine15_mean_n']}",
            f"  met: {a['met']}",
        ]
        p = result["paper"]
        lines += [
            "",
            "Table 2 (step 10 N, hybrid ADRC): paper, six participants: "
            + ", ".join(
                f"{k} {v[0]}..{v[1]}" for k, v in p["table2_step10_hybrid_adrc_six_participants"].items()
            ),
            head,
        ]
        lines += [_row(f"  {k}", v) for k, v in s["table2_step10_hybrid_adrc"].items()]
        lines += [
            "",
            "Table 3 (sine 15 N / 8 s, hybrid ADRC): paper, six participants: "
            + ", ".join(
                f"{k} {v[0]}..{v[1]}" for k, v in p["table3_sine15_hybrid_adrc_six_participants"].items()
            ),
            head,
        ]
        lines += [_row(f"  {k}", v) for k, v in s["table3_sine15_hybrid_adrc"].items()]
        for t, pk, title in (
            ("table4_step10_paper_participant", "table4_step_one_participant", "Table 4 (step)"),
            ("table5_sine15_paper_participant", "table5_sine_one_participant", "Table 5 (sine)"),
        ):
            lines += ["", f"{title}: PID vs hybrid ADRC", head]
            for c in ("pid", "hybrid-adrc"):
                lines.append(_row(f"  paper's {c}", p[pk][c]))
                lines.append(_row(f"  ours, {c}", s[t][c]))
    if "population" in result:
        pop = result["population"]
        lines += ["", f"population of {pop['n']} (fatigue on, designed from each identified model):"]
        for c, v in pop["controllers"].items():
            lines.append(
                f"  {c:<12} unstable {v['unstable_runs']}/{v['runs']}; mean |e| steps p50 "
                f"{v['step_mean_n_p50']} p95 {v['step_mean_n_p95']}; sines p50 {v['sine_mean_n_p50']} "
                f"p95 {v['sine_mean_n_p95']}; activity {v['activity_percent_median']} %"
            )
        lines.append(f"  wins by mean |e|: {pop['wins_by_mean_abs_error']}; met: {pop['met']}")
        lines += [f"  pid wins: {w}" for w in pop["where_pid_wins"]]
    lines.append(f"\nelapsed {result['elapsed_s']} s")
    return "\n".join(lines)
