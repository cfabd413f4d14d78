"""What runs in the web process's worker pool (never in the control process, DESIGN.md section 2):
identification fits, tuning and offline simulations. Top-level functions of plain arguments, so that they
pickle into a spawned worker; they return plain JSON-able dicts."""

from __future__ import annotations

from typing import Any

import numpy as np


def fit_identification(mode: str, u: list[float] | np.ndarray, force_n: list[float] | np.ndarray,
                       period_s: float, previous_model: dict | None = None,
                       alignment: str = "start") -> dict[str, Any]:
    """Fit the Hammerstein model (``full``) or re-fit the IRC only (``irc``, keeping the previous LAD and
    tau); returns ``{"model": model JSON, "identification": the session-sim identification object}``.

    ``alignment="start"``: the station's records pair the force read at the start of a tick with the
    stimulation written at that tick (see ``science.identification.identify``)."""
    from fesdash.science.identification import identify, identify_irc
    from fesdash.science.model import HammersteinModel

    u_arr = np.asarray(u, dtype=float)
    f_arr = np.asarray(force_n, dtype=float)
    if mode == "irc":
        if previous_model is None:
            raise ValueError("the quick (irc) identification needs a previous model of this participant")
        prev = HammersteinModel.from_json(previous_model)
        result = identify_irc(u_arr, f_arr, period_s, prev.lad, prev.tau_s, alignment=alignment)
    else:
        result = identify(u_arr, f_arr, period_s, alignment=alignment)
    return {"model": result.model.to_json(), "identification": result.to_json()}


def tune_parameters(controller: str, model: dict, period_s: float, tolerated_max: float | None = None,
                    slew_per_s: float | None = None) -> dict[str, Any]:
    """The station's design procedure for ``controller`` on ``model`` (the robust tuner; the published
    values for ``hybrid-adrc-paper``), within the session's tolerated maximum when there is one and
    through the safety gate's slew limit on rises (``slew_per_s``) when a session is open."""
    from fesdash.science.controllers import make_controller
    from fesdash.science.model import HammersteinModel
    from fesdash.science.tuning import design_parameters

    params = design_parameters(controller, HammersteinModel.from_json(model), period_s,
                               tolerated_max=tolerated_max, slew_per_s=slew_per_s)
    return dict(make_controller(controller, period_s, params).parameters)


def simulate(model: dict, controller: str, parameters: dict | None, reference: dict, duration_s: float,
             period_s: float, seed: int, designed: dict | None = None,
             slew_per_s: float | None = None) -> dict[str, Any]:
    """The tuning preview: the identified model run as a noiseless virtual participant under the chosen
    controller (``designed`` parameters, or designed here) and reference (``simulate_trial``), through
    the station's slew limit on rises when a session is open (``slew_per_s``)."""
    from fesdash.science.closed_loop import simulate_trial
    from fesdash.science.controllers import make_controller
    from fesdash.science.model import HammersteinModel
    from fesdash.science.participant import ParticipantSpec
    from fesdash.science.references import reference_from_json

    hm = HammersteinModel.from_json(model)
    ref = reference_from_json(reference)
    base = designed if designed is not None else tune_parameters(controller, model, period_s,
                                                                  slew_per_s=slew_per_s)
    ctl = make_controller(controller, period_s, {**base, **(parameters or {})})
    spec = ParticipantSpec.from_json({**model, "tolerated_max": hm.irc.t_max})
    run = simulate_trial(ctl, ref, spec, duration_s, period_s, seed, slew_per_s=slew_per_s)
    return {"controller": {"name": controller, "parameters": dict(ctl.parameters)},
            "reference": ref.to_json(),
            "duration_s": duration_s, "period_s": period_s, "metrics": run.metrics.to_json(),
            "t_s": run.t_s.tolist(), "reference_n": run.reference_n.tolist(), "force_n": run.force_n.tolist(),
            "command": run.command.tolist(), "stimulation": run.stimulation.tolist(),
            "z1": np.nan_to_num(run.z1, nan=0.0).tolist()}
