"""The force's noise variance, for weighting the fits (beyond the paper).

The paper's input disturbance acts on the stimulation channel only while stimulation is on, and reaches
the force through the IRC's slope and the LAD: linearised, the force's noise variance is

    var[k] = s^2 + c * sum_j g[j]^2 f'(u[k - d - j])^2          (u > 0 only)

with ``g`` the LAD's impulse response, ``s`` the sensor noise and ``c`` the disturbance's variance. At rest
it is the sensor's alone, on the steep part of the curve it is larger by orders of magnitude. ``s^2`` and
``c`` are fitted to the squared residuals of a first, unweighted fit; the weights are the inverse
variance (feasible weighted least squares). With no input disturbance, ``c`` comes out near zero and the
fit stays unweighted.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import fftconvolve

from fesdash.science.identification.hammerstein import IrcShape, normal_equations
from fesdash.science.lad import Lad
from fesdash.science.plant import filter_activation

#: below this ratio of largest to smallest variance the data are treated as evenly noisy (no weights).
MIN_VARIANCE_RATIO = 3.0


def curve_slope(u: np.ndarray, shape: IrcShape, coefficients: np.ndarray) -> np.ndarray:
    """f'(u) of the fitted IRC (0 at rest, in the dead zone and on the flat top)."""
    x = (np.minimum(u, shape.clamp) - shape.t_min) / shape.scale
    active = (u >= shape.t_min) & (u > 0.0) & (u < shape.clamp)
    slope = np.zeros_like(u)
    xp = np.ones_like(u)
    for j, a in enumerate(coefficients, start=1):
        slope += j * a * xp
        xp = xp * x
    return np.where(active, slope / shape.scale, 0.0)


def noise_sqrt_weights(u: np.ndarray, residual: np.ndarray, lad: Lad, shape: IrcShape,
                       coefficients: np.ndarray, delay_samples: int, period_s: float) -> np.ndarray | None:
    """``1 / sqrt(var)`` for the first ``residual.size`` samples (mean weight 1), or None if the noise is
    about even."""
    n = residual.size
    on = u > 0.0
    q = curve_slope(u, shape, coefficients) ** 2
    if not on.any():
        return None
    # a little variance on the flat parts too: the disturbance pushes u off them
    q = q + 0.05 * float(np.mean(q[on])) * on
    length = min(u.size, int(round(15.0 / (lad.a1 / 2.0) / period_s)) + 1)
    impulse = np.zeros(length)
    impulse[0] = 1.0
    g = filter_activation(lad, impulse, period_s)
    v = fftconvolve(q, g * g)[: u.size]
    if delay_samples > 0:
        v = np.concatenate([np.zeros(delay_samples), v[: u.size - delay_samples]])
    v = v[:n]
    r2 = residual * residual
    c, s2 = normal_equations(np.vstack([v, np.ones(n)]), r2)
    if not (np.isfinite(c) and np.isfinite(s2)) or c <= 0.0:
        return None
    s2 = max(s2, 1e-3 * float(np.mean(r2)))
    var = c * v + s2
    if float(var.max()) < MIN_VARIANCE_RATIO * float(var.min()):
        return None
    w = 1.0 / var
    return np.sqrt(w / float(np.mean(w)))
