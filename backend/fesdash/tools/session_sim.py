"""``fesdash session-sim``: a whole clinical session on a virtual participant at full speed (DESIGN.md s. 5).

1. The max-voltage test: a staircase on the simulated participant up to where they ask to stop
   (``science.closed_loop.max_voltage_staircase``); its last accepted level is the ceiling from then on.
2. The identification experiment (A's ``identification_experiment``) played on the participant, and A's
   ``identify()`` on what the sensor measured.
3. The controllers designed from the *identified* model by the station's procedure
   (``science.tuning.design_parameters``), never with knowledge of the truth, for the station's safety
   gate: its default slew limit on rises for the virtual stimulator (``STATION_SLEW_PER_S``), which every
   trial then runs through as it would on the station.
4. The paper's protocol (``science.references.PAPER_PROTOCOL``) with each controller; a reference above
   the identified ``f_max`` with margin is left out and listed as skipped.

Each trial starts from a rested participant (fatigue, if the file has it, acts within the trial). Seeds:
the participant's (``--seed`` overrides the file's) is the staircase's; the identification uses seed + 1,
trial i seed + 100 + i, so every trial sees its own noise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fesdash.devices.virtual import VirtualStimulator
from fesdash.runtime.gate import default_slew_per_s
from fesdash.science.closed_loop import TrialRun, max_voltage_staircase, simulate_trial
from fesdash.science.controllers import make_controller
from fesdash.science.participant import ParticipantSpec, SimulatedParticipant
from fesdash.science.references import PAPER_PROTOCOL, reference_from_json
from fesdash.science.tuning import design_parameters

PERIOD_S = 0.01
#: A reference is run only if its peak is at most this fraction of the identified f_max (the station
#: refuses one above f_max "with margin", DESIGN.md section 3).
F_MAX_MARGIN = 0.9
SESSION_CONTROLLERS = ("hybrid-adrc", "pid")
#: The station gate's default slew limit on rises for the virtual stimulator (its range in 0.25 s).
STATION_SLEW_PER_S = default_slew_per_s(VirtualStimulator.intensity_range[1])


@dataclass
class SessionOutcome:
    """``report`` is the JSON of ``--json``; ``runs`` the trial records behind it (for benchmarks)."""

    report: dict[str, Any]
    runs: list[TrialRun] = field(default_factory=list)
    model: Any = None


def identify_on(spec: ParticipantSpec, tolerated_max: float, period_s: float, seed: int):
    """Play the identification experiment on the participant and identify from the measured force."""
    from fesdash.science.identification import identification_experiment, identify

    u = np.asarray(identification_experiment(tolerated_max, period_s), dtype=float)
    sim = SimulatedParticipant(spec, period_s, seed=seed)
    force = np.fromiter((sim.step(float(x)).force_n for x in u), dtype=float, count=u.size)
    return identify(u, force, period_s)


def run_session(spec: ParticipantSpec, seed: int, *, participant_json: dict | None = None,
                controllers: tuple[str, ...] = SESSION_CONTROLLERS, period_s: float = PERIOD_S,
                protocol=PAPER_PROTOCOL, parameters: dict[str, dict] | None = None,
                slew_per_s: float | None = STATION_SLEW_PER_S) -> SessionOutcome:
    """The whole session; ``parameters`` (name -> parameters) skips the design for those controllers;
    ``slew_per_s`` is the gate's limit on rises (None: unlimited, as in the paper's simulations)."""
    spec = spec.replace(seed=seed)
    staircase = max_voltage_staircase(spec, period_s, seed)
    ceiling = staircase.tolerated_max
    if ceiling <= 0:
        raise ValueError("max_voltage_test: the participant tolerated no level of the staircase")
    ident = identify_on(spec, ceiling, period_s, seed + 1)
    model = ident.model
    designed = {name: (parameters or {}).get(name)
                or design_parameters(name, model, period_s, tolerated_max=ceiling, slew_per_s=slew_per_s)
                for name in controllers}
    trials, skipped, runs = [], [], []
    for i, (ref_json, duration) in enumerate(protocol):
        reference = reference_from_json(ref_json)
        for name in controllers:
            if reference.peak_n > F_MAX_MARGIN * model.f_max_n:
                skipped.append({"controller": name, "reference": ref_json,
                                "reason": f"{reference.peak_n:g} N is above {F_MAX_MARGIN:g} x the "
                                          f"identified f_max of {model.f_max_n:.2f} N"})
                continue
            controller = make_controller(name, period_s, designed[name])
            run = simulate_trial(controller, reference, spec, duration, period_s, seed + 100 + i,
                                 ceiling=ceiling, model=model, slew_per_s=slew_per_s)
            runs.append(run)
            trials.append({"controller": name, "parameters": designed[name], "reference": ref_json,
                           "duration_s": duration, "metrics": run.metrics.to_json()})
    loaded = dict(participant_json) if participant_json is not None else spec.to_json()
    loaded["seed"] = seed
    report = {"participant": loaded, "max_voltage_test": {"tolerated_max": ceiling},
              "identification": ident.to_json(), "trials": trials, "skipped": skipped}
    return SessionOutcome(report, runs, model)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("session-sim", help="run a whole session on a virtual participant",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--participant", required=True, help="preset name or FILE.json")
    p.add_argument("--protocol", default="paper", choices=["paper"], help="the trial protocol (paper)")
    p.add_argument("--seed", type=int, default=None, help="overrides the participant file's seed")
    add_slew_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (DESIGN.md section 5)")
    p.set_defaults(func=run)


def add_slew_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--slew-per-s", type=float, default=STATION_SLEW_PER_S,
                   help="the safety gate's limit on rises, stimulation units per second (default: the "
                        f"station's for the virtual stimulator, {STATION_SLEW_PER_S:g}; 0: unlimited, as in "
                        "the paper's simulations)")


def slew_from_args(args: argparse.Namespace) -> float | None:
    """``--slew-per-s``: None for 0 (unlimited); a negative or non-finite value is refused."""
    value = args.slew_per_s
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"--slew-per-s: must be a finite number >= 0, got {value!r}")
    return None if value == 0 else float(value)


def run(args: argparse.Namespace) -> int:
    from fesdash.devices.participants import load_participant_json

    try:
        raw = load_participant_json(args.participant)
        spec = ParticipantSpec.from_json(raw)
        slew = slew_from_args(args)
    except ValueError as exc:
        print(f"fesdash session-sim: {exc}", file=sys.stderr)
        return 2
    seed = args.seed if args.seed is not None else (spec.seed if spec.seed is not None else 0)
    outcome = run_session(spec, seed, participant_json=raw, slew_per_s=slew)
    if args.json:
        print(json.dumps(outcome.report, indent=2))
    else:
        print(format_text(outcome.report))
    return 0


def format_text(report: dict[str, Any]) -> str:
    ident = report["identification"]
    lines = [f"max-voltage test: tolerated maximum {report['max_voltage_test']['tolerated_max']:g}",
             f"identified: tau {ident.get('tau')} s (paper's rule {ident.get('tau_paper_rule')} s), "
             f"IRC order {ident.get('irc', {}).get('order')}, f_max {ident.get('irc', {}).get('f_max')} N",
             f"{'controller':<14}{'reference':<22}{'max':>8}{'mean':>8}{'mode':>8}{'std':>8}"
             f"{'stim std %':>12}{'activity %':>12}{'at 0':>7}{'at cap':>8}"]
    for t in report["trials"]:
        r = t["reference"]
        ref = f"{r['kind']} {r['amplitude']:g} N" + (f" / {r['period_s']:g} s" if "period_s" in r else "")
        m = t["metrics"]
        lines.append(f"{t['controller']:<14}{ref:<22}{m['max']:>8.3f}{m['mean']:>8.3f}{m['mode']:>8.3f}"
                     f"{m['std']:>8.3f}{_num(m.get('stimulation_std_percent'), 12, 1)}"
                     f"{_num(m.get('stimulation_activity_percent'), 12, 1)}"
                     f"{_num(m.get('stimulation_at_zero_fraction'), 7, 2)}"
                     f"{_num(m.get('stimulation_at_ceiling_fraction'), 8, 2)}")
    for s in report["skipped"]:
        lines.append(f"skipped: {s['controller']} {s['reference']}: {s['reason']}")
    return "\n".join(lines)


def _num(value: float | None, width: int, digits: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"
