"""The tracking run: a controller, a reference and a duration; the paper's statistics at the end.

Every tick the controller (``science.controllers``, one protocol for all) gets the time since the start,
the measured force and what the gate let through on the previous tick (``applied_last``), and is told the
gate's ceiling whenever it changes, so that it saturates at what the gate lets through instead of winding
up against it (DESIGN.md section 3). The run lasts ``round(duration_s / h) + 1`` ticks, one record per tick
at ``t = k h`` with the force measured at that tick, exactly as ``science.closed_loop.simulate_trial``
records an offline trial, so that station and simulation figures compare like for like. At the end,
``compute_metrics`` on ``steady_state_window``, with the stimulation the gate let through
at each tick (``applied_last`` of the next tick) and the gate's ceiling for the smoothness figures.

The controller's parameters come from the caller: the design procedure (``design_controller``, the tuner)
runs in the web process's worker pool, never in the control process; with ``parameters=None`` the
controller's preset is used (and the result says so).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fesdash.runtime.events import StationRefused
from fesdash.runtime.gate import SafetyGate
from fesdash.runtime.procedures.base import Procedure, Step, check_positive, model_from_json

KIND = "tracking"
#: A reference may ask for at most this fraction of the force the participant can give under the ceiling
#: (the identified ``f_max``, or ``f(ceiling)`` when the ceiling is below ``t_max``).
REFERENCE_MARGIN = 0.95
MAX_DURATION_S = 600.0


class TrackingRun(Procedure):
    def __init__(self, trial_id: Any, period_s: float, controller: Any, reference: Any, duration_s: float,
                 model: Any, ceiling: float, parameters_source: str) -> None:
        super().__init__(trial_id=trial_id, period_s=period_s, kind=KIND,
                         parameters={"controller": controller.name, "parameters": dict(controller.parameters),
                                     "parameters_source": parameters_source,
                                     "reference": reference.to_json(), "duration_s": duration_s})
        self.controller = controller
        self.reference = reference
        self.duration_s = duration_s
        self.model = model
        self.n_ticks = int(round(duration_s / period_s)) + 1
        self._ceiling = float(ceiling)
        controller.reset(reference, model, self._ceiling)
        self._n = 0
        self._t = np.empty(self.n_ticks)
        self._r = np.empty(self.n_ticks)
        self._y = np.empty(self.n_ticks)
        # what the gate wrote at tick k, learnt at tick k + 1 (NaN until then), and its ceiling at tick k
        self._s = np.full(self.n_ticks, np.nan)
        self._c = np.empty(self.n_ticks)
        self._last_force = 0.0

    def on_step(self, t_s: float, force_n: float, applied_last: float, ceiling: float) -> Step:
        if ceiling != self._ceiling:
            self._ceiling = ceiling
            self.controller.set_ceiling(ceiling)
        if self._n > 0:
            self._s[self._n - 1] = applied_last
        if self._n >= self.n_ticks:
            self.finish(self._result(self._n), "The tracking trial is complete.")
            return Step(None)
        if math.isfinite(force_n):
            self._last_force = force_n
        t = self._n * self.period_s
        command = self.controller.step(t, self._last_force, applied_last)
        r = self.reference.value(t)
        self._t[self._n], self._r[self._n], self._y[self._n] = t, r, self._last_force
        self._c[self._n] = self._ceiling
        self._n += 1
        return Step(command, r, self.controller.observer_state)

    def _result(self, n: int) -> dict:
        from fesdash.science.metrics import compute_metrics
        from fesdash.science.references import steady_state_window

        result: dict = {"controller": self.controller.name, "parameters": dict(self.controller.parameters),
                        "reference": self.reference.to_json(), "duration_s": self.duration_s,
                        "samples": n, "metrics": None}
        if n >= 2:
            end = (n - 1) * self.period_s
            window = steady_state_window(self.reference, min(self.duration_s, end) or self.period_s)
            try:
                metrics = compute_metrics(self._t[:n], self._r[:n], self._y[:n], window,
                                          stimulation=self._s[:n], ceiling=self._c[:n])
                result["metrics"] = metrics.to_json()
            except ValueError as exc:  # e.g. stopped before the steady-state window began
                result["metrics_unavailable"] = str(exc)
        return result

    def partial_result(self) -> dict:
        result = self._result(self._n)
        result["complete"] = False
        return result


def make_tracking_run(trial_id: Any, period_s: float, gate: SafetyGate, max_voltage_done: bool,
                      controller: str, parameters: dict | None, reference_json: Any, duration_s: Any,
                      model_json: Any) -> TrackingRun:
    """Check the preconditions (refusing with a sentence a clinician understands) and build the run."""
    from fesdash.science.controllers import CONTROLLER_NAMES, ControllerError, make_controller
    from fesdash.science.references import ReferenceError, reference_from_json

    if controller not in CONTROLLER_NAMES:
        raise StationRefused(f"controller must be one of {', '.join(CONTROLLER_NAMES)}, not {controller!r}.",
                             422)
    duration = check_positive("duration_s", duration_s)
    if duration > MAX_DURATION_S:
        raise StationRefused(f"duration_s must be at most {MAX_DURATION_S:g} s, not {duration:g}.", 422)
    try:
        reference = reference_from_json(reference_json)
    except (ReferenceError, ValueError, TypeError, KeyError) as exc:
        raise StationRefused(f"The reference is not valid: {exc}", 422) from None
    if not max_voltage_done or gate.tolerated_max is None:
        raise StationRefused("Run the max-voltage test of this session first: tracking needs the "
                             "participant's tolerated maximum.", 409)
    if model_json is None:
        raise StationRefused("There is no identified model for this participant: run the identification "
                             "first.", 409)
    model = model_from_json(model_json)
    ceiling = gate.ceiling
    irc = model.irc
    reachable = irc.f_max_n if ceiling >= irc.t_max else irc.force_scalar(ceiling)
    allowed = REFERENCE_MARGIN * reachable
    peak = _reference_peak(reference, duration, period_s)
    if peak > allowed + 1e-9:
        raise StationRefused(f"The reference asks for up to {peak:.1f} N, more than this participant can "
                             f"give under the present ceiling: at most {allowed:.1f} N "
                             f"({REFERENCE_MARGIN:.0%} of {reachable:.1f} N from the identified model).", 422)
    try:
        ctrl = make_controller(controller, period_s, parameters)
    except (ControllerError, ValueError, TypeError) as exc:
        raise StationRefused(f"The controller's parameters are not valid: {exc}", 422) from None
    return TrackingRun(trial_id, period_s, ctrl, reference, duration, model, ceiling,
                       "preset" if parameters is None else "given")


def _reference_peak(reference: Any, duration_s: float, period_s: float) -> float:
    peak = getattr(reference, "peak_n", None)
    if isinstance(peak, (int, float)) and math.isfinite(peak):
        return float(peak)
    n = int(round(duration_s / period_s)) + 1
    return max(reference.value(k * period_s) for k in range(n))
