"""The hybrid ADRC of paper Fig. 6 (MATH.md section 3), and the linear ADRC as its linear special case.

Structure, per tick:

1. The force command of the last tick goes into the delay line of "Time Delay 2": the ESO is fed the force
   command of ``d = round(tau / h)`` ticks ago, in step with the delayed output (the plant
   ``x(k+1) = Phi x(k) + Gamma w(k - d)``). Without the delayed input the ESO gets the newest command, as a
   plain ADRC would. *Which* command (issue 12): the controller's own, saturated to ``[0, f(ceiling)]``,
   when the gate raised the stimulation last tick; what the gate applied, ``f(applied_last)``, otherwise.
   Only the gate's slew limit can cut a rise (the controller already saturates at the ceiling it is told),
   and that cut must reach ``z3`` as disturbance: the limit clips rises only, so a command with tick-to-tick
   jitter comes out lower on average, and an ESO told the clipped value "explains" the shortfall as input,
   ``z3`` never sees it, and the loop keeps a steady error ``b0 / k01`` times the mean shortfall (the
   state feedback is the only correction left: ``E[w] - E[u_eso] = k01 (r - E[y]) / b0`` in a steady
   state of the linear ESO). Any other cut (the gate held or lowered the stimulation: a ramp-down, an
   e-stop, a ceiling the controller has not been told yet) is fed as applied, so that the observer does not
   wind up against a clamp it does not know about (docs/safety.md).
2. ESO update with the measured force (``fesdash.science.adrc.eso``; ``fal`` or linear, optionally
   model-assisted).
3. The target: the TD's ``(v1, v2)`` following the reference (paper eq. 12), or the reference's own
   derivatives when the TD is off (linear ADRC). Options beyond the paper: ``derivative_feedforward`` adds
   the reference's acceleration (TD ``fh`` or ``r''``; without a TD also ``r'``), ``preview`` aims at the
   reference ``tau`` ahead (every protocol reference is known in advance).
4. NLSEF (paper eq. 13) gives the force command ``w = (u0 - z3) / b``; it is saturated to ``[0, f(ceiling)]``
   and turned into stimulation by the inverse IRC (the compensation of Fig. 6).
"""

from __future__ import annotations

import math
from typing import Any

from fesdash.science.adrc.eso import EsoConfig, ExtendedStateObserver
from fesdash.science.adrc.nlsef import Nlsef, NlsefConfig
from fesdash.science.adrc.td import TrackingDifferentiator
from fesdash.science.controllers.base import (
    ControllerError,
    ForceDomain,
    check_bool,
    check_number,
    merge_parameters,
)

#: Every parameter of the ADRC family with the values of the paper (sec. 3.2) as the base. ``wc``/``wo``,
#: when set, define a linear NLSEF (``k01 = wc^2, k02 = 2 wc``) and a linear ESO (``beta = 3wo, 3wo^2,
#: wo^3``) by bandwidth and override the explicit gains. ``b0`` None means the model's b0.
ADRC_DEFAULTS: dict[str, Any] = {
    "td": True, "td_r": 1_000_000.0, "td_h0_s": None,
    "eso": "fal", "beta1": 40.0, "beta2": 50.0, "beta3": 100.0, "eso_alpha": 0.01, "eso_delta": 0.3,
    "wo": None, "model_assisted": False, "delayed_input": True,
    "nlsef": "fal", "k01": 1.5, "k02": 0.8, "alpha_p": 0.01, "delta0": 0.3, "wc": None,
    "b0": None, "derivative_feedforward": False, "preview": False,
}


class AdrcController:
    """One class for ``hybrid-adrc``, ``hybrid-adrc-paper`` and ``ladrc``; see the module docstring."""

    def __init__(self, name: str, period_s: float, parameters: dict[str, Any] | None = None) -> None:
        if not (isinstance(period_s, int | float) and period_s > 0):
            raise ControllerError(f"period_s: must be > 0, got {period_s!r}")
        self.name = name
        self.period_s = float(period_s)
        self._params = _validate(name, merge_parameters(name, ADRC_DEFAULTS, parameters))
        self._ready = False

    @property
    def parameters(self) -> dict[str, Any]:
        return dict(self._params)

    @property
    def observer_state(self) -> tuple[float, float, float]:
        if not self._ready:
            return (math.nan, math.nan, math.nan)
        return (self.eso.z1, self.eso.z2, self.eso.z3)

    def set_ceiling(self, ceiling: float) -> None:
        self.fd.set_ceiling(ceiling)

    def reset(self, reference: Any, model: Any, ceiling: float) -> None:
        p, h = self._params, self.period_s
        lad = model.lad
        b0 = float(p["b0"] if p["b0"] is not None else lad.b0)
        if p["wo"] is not None:
            wo = p["wo"]
            betas = (3.0 * wo, 3.0 * wo * wo, wo ** 3)
        else:
            betas = (p["beta1"], p["beta2"], p["beta3"])
        nonlinear = p["eso"] == "fal" and p["wo"] is None
        alpha = p["eso_alpha"]
        self.eso = ExtendedStateObserver(EsoConfig(
            *betas, b0=b0, period_s=h, nonlinear=nonlinear, alpha1=alpha, alpha2=alpha, alpha3=alpha,
            delta=p["eso_delta"], a0=float(lad.a0), a1=float(lad.a1), model_assisted=p["model_assisted"]))
        if p["wc"] is not None:
            nl = NlsefConfig(p["wc"] ** 2, 2.0 * p["wc"], 1.0, 1.0, b0)
        else:
            linear = p["nlsef"] == "linear"
            nl = NlsefConfig(p["k01"], p["k02"], 1.0 if linear else p["alpha_p"], p["delta0"], b0)
        self.nlsef = Nlsef(nl)
        self.td = TrackingDifferentiator(p["td_r"], h, p["td_h0_s"]) if p["td"] else None
        self.reference = reference
        self.fd = ForceDomain(model.irc, ceiling)
        d = int(model.delay_samples(h)) if p["delayed_input"] else 0
        self._line = [0.0] * max(d - 1, 0)   # w(k-1) .. w(k-d+1): the ESO reads w(k-d)
        self._li = 0
        self._preview_s = float(model.tau_s) if p["preview"] else 0.0
        self._dff = bool(p["derivative_feedforward"])
        self._ma = bool(p["model_assisted"])
        self._a0, self._a1 = float(lad.a0), float(lad.a1)
        self._w_last = 0.0          # the saturated force command of the last tick
        self._applied_prev = 0.0    # what the gate applied the tick before that
        self._ready = True

    def step(self, t_s: float, measured_n: float, applied_last: float) -> float:
        # the ESO's input (module docstring, step 1): a rise can only have been cut by the slew limit, whose
        # cut is disturbance; anything else the gate did is the truth
        w_in = self._w_last if applied_last > self._applied_prev else self.fd.to_force(applied_last)
        self._applied_prev = applied_last
        line = self._line
        if line:
            i = self._li
            u_eso = line[i]
            line[i] = w_in
            self._li = i + 1 if i + 1 < len(line) else 0
        else:
            u_eso = w_in
        eso = self.eso
        z1, z2, z3 = eso.step(measured_n, u_eso)
        tt = t_s + self._preview_s
        if self.td is not None:
            v1, v2, fh = self.td.step(self.reference.value(tt))
            a_ff = fh if self._dff else 0.0
        else:
            v1, r1, r2 = self.reference.derivatives(tt)
            if self._dff:
                v2, a_ff = r1, r2
            else:
                v2 = a_ff = 0.0
        model_terms = self._a0 * z1 + self._a1 * z2 if self._ma else 0.0
        w = self.nlsef.control(v1 - z1, v2 - z2, z3, a_ff, model_terms)
        w_sat, u_stim = self.fd.to_stimulation(w)
        self._w_last = w_sat
        return u_stim


def _validate(name: str, p: dict[str, Any]) -> dict[str, Any]:
    for key in ("td", "model_assisted", "delayed_input", "derivative_feedforward", "preview"):
        check_bool(p, key)
    if p["eso"] not in ("fal", "linear"):
        raise ControllerError(f"eso: must be 'fal' or 'linear', got {p['eso']!r}")
    if p["nlsef"] not in ("fal", "linear"):
        raise ControllerError(f"nlsef: must be 'fal' or 'linear', got {p['nlsef']!r}")
    for key in ("td_r", "beta1", "beta2", "beta3", "eso_delta", "k01", "k02", "delta0"):
        p[key] = check_number(p, key)
    for key in ("eso_alpha", "alpha_p"):
        p[key] = check_number(p, key, high=1.5)
    for key in ("wc", "wo", "b0", "td_h0_s"):
        if p[key] is not None:
            p[key] = check_number(p, key)
    if p["wo"] is not None and p["eso"] != "linear":
        raise ControllerError("wo: sets a linear ESO by bandwidth; use it with eso 'linear'")
    if p["wc"] is not None and p["nlsef"] != "linear":
        raise ControllerError("wc: sets a linear feedback by bandwidth; use it with nlsef 'linear'")
    return p
