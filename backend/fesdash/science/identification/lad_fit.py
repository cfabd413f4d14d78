"""The LAD fit (paper sec. 2.2.2 and MATH.md section 2): the paper's discretised least squares as the initial
guess, then output error.

Gain convention: the LAD has unit DC gain (``b0 = a0``), so the IRC is the static force curve in N; the
free LAD parameters are ``a1`` and ``a0``.

*Initial guess.* Equation-error (ARX) least squares of a second-order difference equation, the Hammerstein
input expanded in powers of u (so no IRC is needed yet), on data averaged over 50 ms blocks (at 100 Hz the
equation error is dominated by sensor noise and the estimate is badly biased: MATH.md section 2). The
discrete poles are mapped back with ``s = ln(z) / h``.

*Output error.* Levenberg-Marquardt on the simulated force's residual over
``(ln a1, ln a0, t_min)``; for each trial the IRC coefficients are solved linearly (variable projection),
so the joint Hammerstein fit and the LAD fit settle together.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np

from fesdash.science.identification.hammerstein import (
    FitRows,
    IrcShape,
    filtered_basis,
    normal_equations,
    solve,
)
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
        a = np.vstack([-yb[rows - 1], -yb[rows - 2], phi[:, rows - 1 - dd], phi[:, rows - 2 - dd]])
        theta = normal_equations(a, yb[rows])
        r = yb[rows] - theta @ a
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


def refine_output_error(u: np.ndarray, y: np.ndarray, rows: FitRows, period_s: float, d: int,
                        shape: IrcShape, lad: Lad, u_top: float, *, max_iterations: int = 25,
                        rtol: float = 1e-9) -> OutputErrorFit:
    """Minimise the simulated force's residual over (ln a1, ln a0, t_min), IRC coefficients by projection.
    ``rtol``: stop once an iteration lowers the sum of squares by less than this fraction."""

    def residual(theta: np.ndarray) -> np.ndarray:
        trial_lad = unit_gain_lad(math.exp(theta[0]), math.exp(theta[1]))
        trial = IrcShape(float(theta[2]), shape.clamp, shape.scale, shape.order)
        return solve(filtered_basis(u, trial, trial_lad, period_s), d, y, rows).residual

    hi_t = shape.clamp - 0.05 * u_top
    lo = np.array([math.log(1e-3), math.log(1e-4), 0.0])
    hi = np.array([math.log(1e3), math.log(1e4), hi_t])
    x0 = np.array([math.log(lad.a1), math.log(lad.a0), float(np.clip(shape.t_min, 0.0, hi_t - 1e-6))])
    x, sse, nfev = levenberg_marquardt(residual, x0, lo, hi, np.array([0.1, 0.1, 0.02 * u_top]),
                                       max_iterations=max_iterations, rtol=rtol)
    out_lad = unit_gain_lad(math.exp(x[0]), math.exp(x[1]))
    out_shape = IrcShape(float(x[2]), shape.clamp, shape.scale, shape.order)
    fit = solve(filtered_basis(u, out_shape, out_lad, period_s), d, y, rows)
    return OutputErrorFit(out_lad, out_shape, fit.coefficients, fit.sse, nfev)


def levenberg_marquardt(fun, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, scale: np.ndarray, *,
                        max_iterations: int = 40, rtol: float = 1e-10) -> tuple[np.ndarray, float, int]:
    """Bounded Levenberg-Marquardt (Marquardt's diagonal scaling, steps clipped to the box) for a few
    parameters and a long residual: forward-difference Jacobian, normal equations by ``einsum``.

    Written out rather than ``scipy.optimize.least_squares`` because the latter's per-iteration
    factorisations of the (n x 3) Jacobian go through a multithreaded BLAS, which on a shared 2-core
    machine costs more than the residuals themselves. Returns (x, sum of squares, evaluations).
    """
    x = np.clip(np.asarray(x0, dtype=float), lo, hi)
    r = fun(x)
    cost = float(r @ r)
    nfev = 1
    lam = 1e-3
    p = x.size
    for _ in range(max_iterations):
        jac = np.empty((p, r.size))
        for i in range(p):
            step = 1e-5 * scale[i]
            xi = x.copy()
            xi[i] += step
            if xi[i] > hi[i]:
                xi[i] = x[i] - step
                step = -step
            jac[i] = (fun(xi) - r) / step
            nfev += 1
        a = np.einsum("in,jn->ij", jac, jac)
        g = np.einsum("in,n->i", jac, r)
        diag = np.maximum(np.diag(a), 1e-12 * max(float(np.max(np.diag(a))), 1e-300))
        improved = False
        for _ in range(10):
            try:
                delta = np.linalg.solve(a + lam * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = np.clip(x + delta, lo, hi)
            r_new = fun(x_new)
            nfev += 1
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                gain = (cost - cost_new) / max(cost, 1e-300)
                x, r, cost = x_new, r_new, cost_new
                lam = max(lam / 5.0, 1e-12)
                improved = True
                break
            lam *= 4.0
        if not improved or gain < rtol or np.max(np.abs(delta) / scale) < 1e-9:
            break
    return x, cost, nfev
