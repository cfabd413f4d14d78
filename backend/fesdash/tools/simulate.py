"""``fesdash simulate``: one controller on one virtual participant and one reference (DESIGN.md section 5).

The controller is designed by the station's procedure (``science.tuning.design_parameters``) from the
participant's true model (``--design-from truth``, the default) or from the model an identification on
that participant gives (``--design-from identified``: max-voltage staircase, identification experiment,
``identify()``); ``--parameters JSON`` skips the design and uses the controller's preset overridden by them.
The ceiling is the participant's tolerated maximum (from the staircase with ``identified``). The design
and the trial go through the station gate's slew limit on rises (``--slew-per-s``, as ``session-sim``).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

from fesdash.science.closed_loop import max_voltage_staircase, simulate_trial
from fesdash.science.controllers import CONTROLLER_NAMES, ControllerError, make_controller
from fesdash.science.participant import ParticipantSpec
from fesdash.science.references import (
    ReferenceError,
    parse_reference_spec,
    protocol_duration_s,
    reference_from_json,
)
from fesdash.science.tuning import design_parameters
from fesdash.tools.session_sim import add_slew_argument, slew_from_args

PERIOD_S = 0.01


def read_csv_reference(path: Path) -> dict[str, Any]:
    """A CSV of time (s) and force (N) columns, an optional header line, ``#`` comments allowed."""
    t_s, force_n = [], []
    with path.open(newline="", encoding="utf-8") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            if not row or row[0].lstrip().startswith("#"):
                continue
            try:
                t, f = float(row[0]), float(row[1])
            except (ValueError, IndexError):
                if not t_s:
                    continue                     # a header line
                raise ReferenceError(f"reference: {path}, line {lineno}: expected two numbers "
                                     "(time s, force N)") from None
            t_s.append(t)
            force_n.append(f)
    return {"kind": "csv", "t_s": t_s, "force_n": force_n, "source": path.name}


def reference_argument(text: str) -> dict[str, Any]:
    path = Path(text)
    if text.lower().endswith(".csv") or path.is_file():
        if not path.is_file():
            raise ReferenceError(f"reference: no such CSV file {text!r}")
        return read_csv_reference(path)
    if text.lstrip().startswith("{"):
        return json.loads(text)
    return parse_reference_spec(text)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("simulate", help="simulate one controller on a virtual participant",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--participant", required=True, help="preset name or FILE.json")
    p.add_argument("--controller", required=True, choices=CONTROLLER_NAMES)
    p.add_argument("--reference", required=True, help="step:N, sine:N:PERIOD, ramp:N:S, staircase:N,N:HOLD, "
                                                      "FILE.csv (time, force) or a JSON object")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: the paper's trial length)")
    p.add_argument("--seed", type=int, default=None, help="overrides the participant file's seed")
    p.add_argument("--design-from", choices=["truth", "identified"], default="truth")
    p.add_argument("--parameters", default=None, help="JSON object of controller parameters (skips design)")
    add_slew_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="OUT.html", default=None, help="write a plotly figure")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fesdash.devices.participants import load_participant_json

    try:
        raw = load_participant_json(args.participant)
        spec = ParticipantSpec.from_json(raw)
        ref_json = reference_argument(args.reference)
        reference = reference_from_json(ref_json)
        given = json.loads(args.parameters) if args.parameters else None
        if given is not None and not isinstance(given, dict):
            raise ControllerError("parameters: must be a JSON object")
        if given is not None:
            make_controller(args.controller, PERIOD_S, given)       # validate before any work
        duration = args.duration if args.duration is not None else protocol_duration_s(reference)
        if not duration > 0:
            raise ValueError(f"duration: must be > 0, got {duration!r}")
        slew = slew_from_args(args)
    except (ValueError, json.JSONDecodeError) as exc:
        print(f"fesdash simulate: {exc}", file=sys.stderr)
        return 2
    seed = args.seed if args.seed is not None else (spec.seed if spec.seed is not None else 0)
    spec = spec.replace(seed=seed)
    design_info: dict[str, Any] = {"design_from": args.design_from}
    if args.design_from == "identified":
        from fesdash.tools.session_sim import identify_on

        ceiling = max_voltage_staircase(spec, PERIOD_S, seed).tolerated_max
        model = identify_on(spec, ceiling, PERIOD_S, seed + 1).model
        design_info["model"] = model.to_json()
    else:
        ceiling, model = spec.tolerated_max, spec.model
    parameters = given if given is not None else design_parameters(args.controller, model, PERIOD_S,
                                                                   tolerated_max=ceiling, slew_per_s=slew)
    controller = make_controller(args.controller, PERIOD_S, parameters)
    run_ = simulate_trial(controller, reference, spec, duration, PERIOD_S, seed + 100, ceiling=ceiling,
                          model=model, slew_per_s=slew)
    loaded = dict(raw)
    loaded["seed"] = seed
    report = {"participant": loaded,
              "controller": {"name": args.controller, "parameters": controller.parameters},
              "reference": ref_json, "duration_s": duration, "metrics": run_.metrics.to_json()}
    if args.plot:
        from fesdash.reports.sim_figure import write_simulation_html

        write_simulation_html(run_, args.plot, f"{args.controller} on {args.participant}: {args.reference}")
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        m = report["metrics"]
        print(f"{args.controller} on {args.participant}, {args.reference}, {duration:g} s "
              f"(designed from {args.design_from}; ceiling {ceiling:g})")
        print(f"steady state {m['window_s']}: max {m['max']:.3f} N, mean {m['mean']:.3f} N, "
              f"mode {m['mode']:.3f} N, std {m['std']:.3f} N, rmse {m['rmse']:.3f} N")
        if m["stimulation_std_percent"] is not None:
            print(f"stimulation (after the gate, % of the ceiling): std {m['stimulation_std_percent']:.1f}, "
                  f"activity {m['stimulation_activity_percent']:.1f}, at 0 "
                  f"{m['stimulation_at_zero_fraction']:.2f}, at the ceiling "
                  f"{m['stimulation_at_ceiling_fraction']:.2f} of the window")
        if m["overshoot"] is not None:
            print(f"overshoot {m['overshoot']:.2f} %, rise {m['rise_time_s']} s, "
                  f"settling {m['settling_time_s']} s")
        if design_info.get("model"):
            print(f"identified model: {json.dumps(design_info['model'])}")
        if args.plot:
            print(f"figure: {args.plot}")
    return 0
