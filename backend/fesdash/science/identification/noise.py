"""The force's noise variance, for weighting the fits (beyond the paper).

The paper's input disturbance (white, std ``sigma`` on the stimulation channel, MATH.md section 4) acts
only while stimulation is on and reaches the force through the IRC and the LAD. With ``g`` the LAD's
impulse response, the force's noise variance is about

    var[k] = s^2 + sum_j g[j]^2 Var[f(u[k - d - j] + n)],   n ~ N(0, sigma^2), u > 0 only

``s^2`` (the sensor's) is the residual power at rest; ``sigma`` is chosen on a grid so that the variance
model fits the squared residuals of a first, unweighted fit; the weights are the inverse variance
(feasible weighted least squares). ``Var[f(u + n)]`` is taken on the fitted curve by Gauss-Hermite
quadrature, so that the flat top, where the disturbance can only lower the force, is not overweighted as
a linearisation would. With no input disturbance the variance is even and the fit stays unweighted.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import fftconvolve

from fesdash.science.identification.hammerstein import IrcShape
from fesdash.science.lad import Lad
from fesdash.science.plant import filter_activation

#: below this ratio of largest to smallest variance the data are treated as evenly noisy (no weights).
MIN_VARIANCE_RATIO = 10.0
#: disturbance std candidates, as fractions of the largest intensity in the data.
SIGMA_GRID = (0.02, 0.04, 0.07, 0.1, 0.13, 0.16, 0.2, 0.25, 0.3)
_NODES, _WEIGHTS = np.polynomial.hermite_e.hermegauss(15)
_WEIGHTS = _WEIGHTS / _WEIGHTS.sum()


def curve(u: np.ndarray, shape: IrcShape, coefficients: np.ndarray) -> np.ndarray:
    """The fitted IRC at ``u`` (0 at rest and in the dead zone, flat above the clamp)."""
    x = (np.minimum(u, shape.clamp) - shape.t_min) / shape.scale
    f = np.zeros_like(x)
    xp = np.ones_like(x)
    for a in coefficients:
        xp = xp * x
        f = f + a * xp
    return np.where((u >= shape.t_min) & (u > 0.0), f, 0.0)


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


def disturbed_variance(u: np.ndarray, shape: IrcShape, coefficients: np.ndarray, sigma: float) -> np.ndarray:
    """``Var[f(u + n)]``, n ~ N(0, sigma^2), for u > 0 (0 at rest), by Gauss-Hermite quadrature."""
    on = u > 0.0
    uo = u[on]
    vals = np.stack([curve(uo + sigma * z, shape, coefficients) for z in _NODES])
    mean = _WEIGHTS @ vals
    var = np.zeros_like(u)
    var[on] = np.maximum(_WEIGHTS @ (vals * vals) - mean * mean, 0.0)
    return var


def noise_sqrt_weights(u: np.ndarray, residual: np.ndarray, lad: Lad, shape: IrcShape,
                       coefficients: np.ndarray, delay_samples: int, period_s: float) -> np.ndarray | None:
    """``1 / sqrt(var)`` for the first ``residual.size`` samples (mean weight 1), or None if the noise is
    about even."""
    n = residual.size
    if not np.any(u[:n] > 0.0):
        return None
    length = min(u.size, int(round(15.0 / (lad.a1 / 2.0) / period_s)) + 1)
    impulse = np.zeros(length)
    impulse[0] = 1.0
    g = filter_activation(lad, impulse, period_s)
    g2 = g * g
    r2 = residual * residual
    u_top = float(np.max(u))
    best = None
    for frac in SIGMA_GRID:
        v = fftconvolve(disturbed_variance(u, shape, coefficients, frac * u_top), g2)[: u.size]
        if delay_samples > 0:
            v = np.concatenate([np.zeros(delay_samples), v[: u.size - delay_samples]])
        v = v[:n]
        quiet = v <= 1e-4 * float(v.max())
        s2 = float(np.mean(r2[quiet])) if np.count_nonzero(quiet) >= 100 else float(np.min(r2[r2 > 0]))
        model = s2 + v
        # Gaussian log-likelihood of the residuals under this variance (up to constants)
        score = float(np.sum(np.log(model) + r2 / model))
        if best is None or score < best[0]:
            best = (score, model)
    var = best[1]
    if float(var.max()) < MIN_VARIANCE_RATIO * float(var.min()):
        return None
    w = 1.0 / var
    return np.sqrt(w / float(np.mean(w)))
