"""The PID baseline, made fair (MATH.md section 3), and ``pid-plain``.

``pid``: same period, same inverse-IRC feedforward as the hybrid ADRC (the PID's output is a force command
``w`` turned into stimulation by ``f^-1``), same saturation to ``[0, f(ceiling)]``, integrator anti-windup by
back-calculation from the value the gate actually applied (tracking time ``tt_s``, default
``sqrt(Ti Td)``, Astrom and Hagglund), and the derivative on the measurement through a first-order filter
``Kd s / (Tf s + 1)`` (without it 0.05 N of sensor noise at 100 Hz becomes newtons of command noise).

``pid-plain``: the same law with no inverse IRC: its output is the stimulation itself (gains in device
units per newton): what the paper's comparison most likely used.

Options, off by default and offered so that the comparison with the ADRC's options stays fair:
``preview`` aims at the reference ``tau`` ahead, ``reference_feedforward`` adds the LAD's inverse on the
reference, ``(a0 r + a1 r' + r'') / b0`` (force domain only).
"""

from __future__ import annotations

import math
from typing import Any

from fesdash.science.controllers.base import (
    ControllerError,
    ForceDomain,
    check_bool,
    check_number,
    merge_parameters,
)

PID_DEFAULTS: dict[str, Any] = {
    "kp": 4.44, "ki": 3.33, "kd": 2.22, "tf_s": 0.05, "tt_s": None,
    "preview": False, "reference_feedforward": False,
}


class PidController:
    def __init__(self, name: str, period_s: float, parameters: dict[str, Any] | None = None,
                 *, inverse_irc: bool = True) -> None:
        if not (isinstance(period_s, int | float) and period_s > 0):
            raise ControllerError(f"period_s: must be > 0, got {period_s!r}")
        self.name = name
        self.period_s = float(period_s)
        self.inverse_irc = inverse_irc
        p = merge_parameters(name, PID_DEFAULTS, parameters)
        for key in ("kp", "tf_s"):
            p[key] = check_number(p, key)
        for key in ("ki", "kd"):
            p[key] = check_number(p, key, positive=False, low=0.0)
        if p["tt_s"] is not None:
            p["tt_s"] = check_number(p, "tt_s")
        check_bool(p, "preview")
        check_bool(p, "reference_feedforward")
        if p["reference_feedforward"] and not inverse_irc:
            raise ControllerError("reference_feedforward: needs the inverse IRC (use 'pid', not 'pid-plain')")
        self._params = p
        self._ready = False

    @property
    def parameters(self) -> dict[str, Any]:
        return dict(self._params)

    @property
    def observer_state(self) -> tuple[float, float, float]:
        return (math.nan, math.nan, math.nan)

    def set_ceiling(self, ceiling: float) -> None:
        self.fd.set_ceiling(ceiling)
        self._vmax = self.fd.w_max if self.inverse_irc else self.fd.ceiling

    def reset(self, reference: Any, model: Any, ceiling: float) -> None:
        p, h = self._params, self.period_s
        self.reference = reference
        self.fd = ForceDomain(model.irc, ceiling)
        self._vmax = self.fd.w_max if self.inverse_irc else self.fd.ceiling
        self.kp, self.ki = p["kp"], p["ki"]
        tf = p["tf_s"]
        # Backward Euler of Kd s / (Tf s + 1) on -y: D(k) = Tf/(Tf+h) D(k-1) - Kd/(Tf+h) (y(k) - y(k-1)).
        self._ad = tf / (tf + h)
        self._bd = p["kd"] / (tf + h)
        if p["tt_s"] is not None:
            tt = p["tt_s"]
        elif p["ki"] > 0 and p["kd"] > 0:
            tt = math.sqrt((p["kp"] / p["ki"]) * (p["kd"] / p["kp"]))
        elif p["ki"] > 0:
            tt = 0.5 * p["kp"] / p["ki"]
        else:
            tt = 1.0
        self._aw = h / max(tt, h)
        self._preview_s = float(model.tau_s) if p["preview"] else 0.0
        self._rff = bool(p["reference_feedforward"])
        lad = model.lad
        self._a0, self._a1, self._inv_b0 = float(lad.a0), float(lad.a1), 1.0 / float(lad.b0)
        self._i = 0.0
        self._d = 0.0
        self._y_prev = None
        self._v_prev = 0.0
        self._ready = True

    def step(self, t_s: float, measured_n: float, applied_last: float) -> float:
        h = self.period_s
        applied = self.fd.to_force(applied_last) if self.inverse_irc else applied_last
        # Anti-windup by back-calculation: pull the integrator towards what the gate let through last tick.
        self._i += self._aw * (applied - self._v_prev)
        tt = t_s + self._preview_s
        if self._rff:
            r, r1, r2 = self.reference.derivatives(tt)
            ff = (self._a0 * r + self._a1 * r1 + r2) * self._inv_b0
        else:
            r = self.reference.value(tt)
            ff = 0.0
        y = measured_n
        e = r - y
        y_prev = y if self._y_prev is None else self._y_prev
        self._d = self._ad * self._d - self._bd * (y - y_prev)
        self._y_prev = y
        v = self.kp * e + self._i + self._d + ff
        self._i += h * self.ki * e
        self._v_prev = v
        if self.inverse_irc:
            return self.fd.to_stimulation(v)[1]
        if v <= 0.0:
            return 0.0
        return v if v < self._vmax else self._vmax
