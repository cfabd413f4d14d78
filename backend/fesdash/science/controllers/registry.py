"""Controller names, their presets, and the factory (DESIGN.md section 5).

``make_controller(name, period_s, parameters)`` builds one from a preset overridden by ``parameters``;
``design_controller(name, model, period_s)`` is the station's design procedure from an identified model
(``fesdash.science.tuning.design_parameters``: the robust tuner for the tuned controllers, the published
values for the paper's preset).
"""

from __future__ import annotations

from typing import Any

from fesdash.science.controllers.base import Controller, ControllerError
from fesdash.science.controllers.hybrid_adrc import AdrcController
from fesdash.science.controllers.pid import PidController

#: The project's default hybrid ADRC (what the benchmark shows to work; ``design_controller`` tunes
#: ``wc``, ``wo`` and ``td_r`` for each identified model, these are the tuner's values for the paper
#: participant through the station gate's default slew limit, 400 %/s, found before issue 12 told the ESO
#: the controller's own command on the gate's rises; the tuner now gives td_r 3737, wo 11.51, wc 4.13,
#: robust cost 0.282 N against 0.288 N for these, docs/benchmarks.md "Steady bias"): the paper's structure
#: (TD, ESO with Time Delay 2, state feedback, inverse IRC) with a linear, bandwidth-parametrised ESO and
#: feedback, and both options beyond the paper switched on (reference-derivative feedforward from the TD,
#: preview by tau).
HYBRID_ADRC: dict[str, Any] = {
    "td": True, "td_r": 1522.0, "eso": "linear", "wo": 11.63, "nlsef": "linear", "wc": 3.97,
    "delayed_input": True, "model_assisted": False, "derivative_feedforward": True, "preview": True,
}
#: The paper's published values (sec. 3.2), our reading: fal ESO and fal NLSEF with the one alpha and
#: delta the paper gives, b = the identified b0, Time Delay 2 on.
HYBRID_ADRC_PAPER: dict[str, Any] = {}
#: Linear ADRC (Gao 2003) by bandwidth, the reference point of MATH.md section 3 (wc = 4, wo = 20) with
#: the delayed-input ESO; no TD, no feedforward options.
LADRC: dict[str, Any] = {
    "td": False, "eso": "linear", "wo": 20.0, "nlsef": "linear", "wc": 4.0, "delayed_input": True,
}
#: SIMC-style reference point on the paper participant (MATH.md section 3).
PID: dict[str, Any] = {"kp": 4.44, "ki": 3.33, "kd": 2.22, "tf_s": 0.05}
#: The same, rescaled to stimulation units by the paper participant's mean IRC slope (26.5 N over
#: 16.3 .. 86.9 %: 0.376 N/%).
PID_PLAIN: dict[str, Any] = {"kp": 11.8, "ki": 8.86, "kd": 5.9, "tf_s": 0.05}

PRESETS: dict[str, dict[str, Any]] = {
    "hybrid-adrc": HYBRID_ADRC,
    "hybrid-adrc-paper": HYBRID_ADRC_PAPER,
    "ladrc": LADRC,
    "pid": PID,
    "pid-plain": PID_PLAIN,
}
CONTROLLER_NAMES: tuple[str, ...] = tuple(PRESETS)


def make_controller(name: str, period_s: float, parameters: dict[str, Any] | None = None) -> Controller:
    """A controller from its preset, overridden by ``parameters``; errors name the bad key."""
    if name not in PRESETS:
        raise ControllerError(f"controller: unknown name {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    if parameters is not None and not isinstance(parameters, dict):
        raise ControllerError("parameters: must be an object of parameter names and values")
    merged = {**PRESETS[name], **(parameters or {})}
    if name in ("pid", "pid-plain"):
        return PidController(name, period_s, merged, inverse_irc=(name == "pid"))
    return AdrcController(name, period_s, merged)


def design_controller(name: str, model: Any, period_s: float) -> Controller:
    """The station's design procedure: parameters chosen from ``model`` alone (see ``tuning``)."""
    from fesdash.science.tuning import design_parameters

    return make_controller(name, period_s, design_parameters(name, model, period_s))
