"""The model's simulation: the plant a virtual participant and the offline simulations step.

Timing convention, the same for ``Plant.step`` and ``simulate``: the stimulation ``u[k]`` is held over the
period ``[k h, (k+1) h)`` (zero-order hold); the IRC output ``w = f(u)`` passes the electromechanical delay
(``d = round(tau / h)`` periods) and the exactly discretised LAD; ``step`` returns the force at the *end* of
the period, ``F((k+1) h)``, so ``simulate(model, u, h)[k] == F((k+1) h)`` from rest.

With ``substeps = m`` the plant runs at ``h / m`` inside each period (the delay then resolves to
``round(tau m / h)`` sub-periods), which a virtual participant may use to be closer to continuous time than
the controller that drives it (MATH.md section 1).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from fesdash.science.irc import check_number
from fesdash.science.lad import DiscreteLad, Lad
from fesdash.science.model import HammersteinModel


class Plant:
    """One period at a time, plain Python floats (a few hundred nanoseconds a step)."""

    def __init__(self, model: HammersteinModel, period_s: float, substeps: int = 1) -> None:
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps: must be an integer >= 1, got {substeps!r}")
        self.model = model
        self.period_s = check_number(period_s, "period_s", positive=True)
        self.substeps = substeps
        sub_h = self.period_s / substeps
        self.discrete_lad = model.lad.discretize(sub_h)
        (self._a11, self._a12), (self._a21, self._a22) = self.discrete_lad.ad
        self._b1, self._b2 = self.discrete_lad.bd
        self.delay_subsamples = int(round(model.tau_s / sub_h))
        self._force = model.irc.force_scalar
        self.reset()

    def reset(self) -> None:
        """Back to rest: no force, nothing in the delay line."""
        self._x1 = 0.0
        self._x2 = 0.0
        self._buf = [0.0] * self.delay_subsamples
        self._i = 0

    @property
    def force_n(self) -> float:
        """The force now (at the end of the last period stepped)."""
        return self._x1

    def step(self, u: float) -> float:
        """Hold stimulation ``u`` for one period; the force at the period's end."""
        return self.step_activation(self._force(u))

    def step_activation(self, w: float) -> float:
        """Hold the IRC output ``w`` (N) for one period (for callers that modify ``f(u)``: fatigue)."""
        d = self.delay_subsamples
        x1 = self._x1
        x2 = self._x2
        a11 = self._a11
        a12 = self._a12
        a21 = self._a21
        a22 = self._a22
        b1 = self._b1
        b2 = self._b2
        if self.substeps == 1:
            if d:
                buf = self._buf
                i = self._i
                v = buf[i]
                buf[i] = w
                i += 1
                self._i = 0 if i == d else i
            else:
                v = w
            self._x1 = a11 * x1 + a12 * x2 + b1 * v
            self._x2 = a21 * x1 + a22 * x2 + b2 * v
            return self._x1
        buf = self._buf
        i = self._i
        for _ in range(self.substeps):
            if d:
                v = buf[i]
                buf[i] = w
                i += 1
                if i == d:
                    i = 0
            else:
                v = w
            x1, x2 = a11 * x1 + a12 * x2 + b1 * v, a21 * x1 + a22 * x2 + b2 * v
        self._i = i
        self._x1 = x1
        self._x2 = x2
        return x1


def filter_activation(lad: Lad | DiscreteLad, w: np.ndarray, period_s: float | None = None) -> np.ndarray:
    """The LAD's response to a held activation sequence ``w`` from rest, ``y[k] = F((k+1) h)``, no delay.

    Vectorised (``scipy.signal.lfilter`` on the ZOH transfer function, shifted one sample so that ``y[k]``
    is the state after ``w[k]`` was applied, as ``Plant.step`` returns it).
    """
    dl = lad if isinstance(lad, DiscreteLad) else lad.discretize(period_s)
    (_, n1, n0), den = dl.transfer_function()
    return lfilter([n1, n0], list(den), np.asarray(w, dtype=float), axis=-1)


def delay(w: np.ndarray, samples: int) -> np.ndarray:
    """``w`` delayed by ``samples`` periods along the last axis, zeros shifted in (rest before)."""
    w = np.asarray(w, dtype=float)
    if samples <= 0:
        return w.copy()
    out = np.zeros_like(w)
    if samples < w.shape[-1]:
        out[..., samples:] = w[..., :-samples]
    return out


def simulate(model: HammersteinModel, u: np.ndarray, period_s: float) -> np.ndarray:
    """The force for a stimulation sequence from rest; equals ``[Plant(model, h).step(x) for x in u]``."""
    u = np.asarray(u, dtype=float)
    w = np.asarray(model.irc.force_n(u), dtype=float)
    return filter_activation(model.lad, delay(w, model.delay_samples(period_s)), period_s)
