"""The LAD fit (paper sec. 2.2.2 and MATH.md section 2): the paper's discretised least squares as the initial
guess, then output error.

Gain convention: the LAD has unit DC gain (``b0 = a0``), so the IRC is the static force curve in N; the
free LAD parameters are ``a1`` and ``a0``.

*Initial guess.* Equation-error (ARX) least squares of a second-order difference equation, the Hammerstein
input expanded in powers of u (so no IRC is needed yet), on data averaged over 50 ms blocks (at 100 Hz the
equation error is dominated by sensor noise and the estimate is badly biased: MATH.md section 2). The
discrete poles are mapped back with ``s = ln(z) / h``.

*Output error.* ``scipy.optimize.least_squares`` on the simulated force's residual over
``(ln a1, ln a0, t_min)``; for each trial the IRC coefficients are solved linearly (variable projection),
so the joint Hammerstein fit and the LAD fit settle together.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from fesdash.science.identification.hammerstein import IrcShape, filtered_basis, solve
from fesdash.science.lad import Lad

#: used when the ARX poles make no physical sense (unstable, oscillating z < 0): poles at -1 rad/s.
FALLBACK_LAD = Lad(1.0, 2.0, 1.0)


@dataclass(frozen=True, slots=True)
class ArxGuess:
    lad: Lad
    t_min: float
    block_delay_s: float
    used_fallback: bool


def unit_gain_lad(a1: float, a0: float) -> Lad:
    return Lad(a0, a1, a0)


def arx_initial_guess(u: np.ndarray, y: np.ndarray, n_train: int, period_s: float, u_top: float,
                      *, block_s: float = 0.05, powers: int = 3, max_delay_s: float = 0.4) -> ArxGuess:
    m = max(1, int(round(block_s / period_s)))
    hb = m * period_s
    nb = n_train // m
    ub = u[: nb * m]
    on = ub > 0.0
    phi = np.stack([np.where(on, (ub / u_top) ** j, 0.0) for j in range(powers + 1)])
    phi = phi.reshape(powers + 1, nb, m).mean(axis=2)
    yb = y[: nb * m].reshape(nb, m).mean(axis=1)
    best = None
    for dd in range(0, int(round(max_delay_s / hb)) + 1):
        k0 = 2 + dd
        if nb - k0 < 10 * (2 * powers + 4):
            break
        rows = np.arange(k0, nb)
        a = np.column_stack([-yb[rows - 1], -yb[rows - 2], phi[:, rows - 1 - dd].T, phi[:, rows - 2 - dd].T])
        theta, *_ = np.linalg.lstsq(a, yb[rows], rcond=None)
        r = yb[rows] - a @ theta
        sse = float(r @ r) / rows.size
        if best is None or sse < best[0]:
            best = (sse, dd, theta)
    if best is None:
        return ArxGuess(FALLBACK_LAD, 0.2 * u_top, 0.0, True)
    _, dd, theta = best
    alpha1, alpha2 = float(theta[0]), float(theta[1])
    beta = theta[2:].reshape(2, powers + 1).sum(axis=0)
    lad, fallback = _continuous_lad(alpha1, alpha2, hb)
    grid = np.linspace(0.0, u_top, 401)[1:]
    gain = 1.0 + alpha1 + alpha2
    static = np.array([sum(beta[j] * (g / u_top) ** j for j in range(powers + 1)) for g in grid]) / gain
    t_min = 0.2 * u_top
    if np.isfinite(static).all() and static.max() > 0:
        above = np.nonzero(static >= 0.03 * static.max())[0]
        if above.size:
            t_min = float(grid[above[0]])
    return ArxGuess(lad, t_min, dd * hb, fallback)


def _continuous_lad(alpha1: float, alpha2: float, hb: float) -> tuple[Lad, bool]:
    disc = cmath.sqrt(alpha1 * alpha1 - 4.0 * alpha2)
    z1, z2 = (-alpha1 + disc) / 2.0, (-alpha1 - disc) / 2.0
    ok = all(abs(z) < 1.0 and (abs(z.imag) > 1e-12 or z.real > 0.0) for z in (z1, z2))
    if not ok:
        return FALLBACK_LAD, True
    s1, s2 = cmath.log(z1) / hb, cmath.log(z2) / hb
    a1, a0 = -(s1 + s2).real, (s1 * s2).real
    if not (math.isfinite(a1) and math.isfinite(a0) and a1 > 0 and a0 > 0):
        return FALLBACK_LAD, True
    return unit_gain_lad(a1, a0), False


@dataclass(frozen=True, slots=True)
class OutputErrorFit:
    lad: Lad
    shape: IrcShape
    coefficients: np.ndarray
    sse: float
    nfev: int


def refine_output_error(u: np.ndarray, y: np.ndarray, rows: np.ndarray, period_s: float, d: int,
                        shape: IrcShape, lad: Lad, u_top: float, *, max_nfev: int = 200) -> OutputErrorFit:
    """Minimise the simulated force's residual over (ln a1, ln a0, t_min), IRC coefficients by projection."""

    def residual(theta: np.ndarray) -> np.ndarray:
        trial_lad = unit_gain_lad(math.exp(theta[0]), math.exp(theta[1]))
        trial = IrcShape(float(theta[2]), shape.clamp, shape.scale, shape.order)
        return solve(filtered_basis(u, trial, trial_lad, period_s), d, y, rows).residual

    hi_t = shape.clamp - 0.05 * u_top
    x0 = np.array([math.log(lad.a1), math.log(lad.a0), float(np.clip(shape.t_min, 0.0, hi_t - 1e-6))])
    res = least_squares(residual, x0, bounds=([math.log(1e-3), math.log(1e-4), 0.0],
                                              [math.log(1e3), math.log(1e4), hi_t]),
                        x_scale=np.array([0.1, 0.1, 0.02 * u_top]), max_nfev=max_nfev, method="trf")
    out_lad = unit_gain_lad(math.exp(res.x[0]), math.exp(res.x[1]))
    out_shape = IrcShape(float(res.x[2]), shape.clamp, shape.scale, shape.order)
    fit = solve(filtered_basis(u, out_shape, out_lad, period_s), d, y, rows)
    return OutputErrorFit(out_lad, out_shape, fit.coefficients, fit.sse, int(res.nfev))
