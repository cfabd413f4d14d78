"""The joint Hammerstein fit's core (MATH.md section 2, way (b)).

Once the LAD and the delay are fixed, the force is *linear* in the IRC's coefficients:
``y(t) = sum_j a_j (G * phi_j(u))(t - tau)``. The IRC is parameterised so that paper eq. 5's dead zone and
saturation are built in and the curve is continuous at ``t_min``:

    f(u) = sum_{j=1..q} a_j x^j,   x = (min(u, clamp) - t_min) / scale   for u >= t_min (and u > 0)
    f(u) = 0                                                           below

so ``p(t_min) = 0`` exactly and the curve is flat above ``clamp`` (set to the polynomial's peak, or the
largest intensity in the data when it has none there). ``scale`` only conditions the least squares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fesdash.science.irc import PolynomialIrc
from fesdash.science.lad import Lad
from fesdash.science.plant import delay, filter_activation


@dataclass(frozen=True, slots=True)
class IrcShape:
    """The nonlinear part of the IRC parameterisation: its dead zone, its flat top, its order."""

    t_min: float
    clamp: float
    scale: float
    order: int


def basis(u: np.ndarray, shape: IrcShape) -> np.ndarray:
    """``(order, n)`` array of ``phi_j(u[k]) = x[k]^j``, zero in the dead zone and at rest."""
    x = (np.minimum(u, shape.clamp) - shape.t_min) / shape.scale
    x = np.where((u >= shape.t_min) & (u > 0.0), x, 0.0)
    out = np.empty((shape.order, u.size))
    p = np.ones_like(x)
    for j in range(shape.order):
        p = p * x
        out[j] = p
    return out


def filtered_basis(u: np.ndarray, shape: IrcShape, lad: Lad, period_s: float) -> np.ndarray:
    """The basis through the LAD (from rest, no delay): ``(order, n)``."""
    return filter_activation(lad, basis(u, shape), period_s)


@dataclass(frozen=True, slots=True)
class LinearFit:
    coefficients: np.ndarray  # a_1..a_q
    residual: np.ndarray      # on the rows fitted
    sse: float


def solve(filtered: np.ndarray, delay_samples: int, y: np.ndarray, rows: np.ndarray) -> LinearFit:
    """Least squares of ``y[rows]`` on the delayed filtered basis."""
    a = delay(filtered, delay_samples)[:, rows].T
    yr = y[rows]
    try:  # normal equations: q <= 5 columns on [0, 1]-scaled powers, well enough conditioned, fast
        coef = np.linalg.solve(a.T @ a, a.T @ yr)
    except np.linalg.LinAlgError:
        coef, *_ = np.linalg.lstsq(a, yr, rcond=None)
    r = yr - a @ coef
    return LinearFit(coef, r, float(r @ r))


def to_polynomial(coefficients: np.ndarray, shape: IrcShape) -> np.ndarray:
    """``c0..cq`` in powers of u of ``sum_j a_j ((u - t_min) / scale)^j``."""
    x = np.polynomial.Polynomial([-shape.t_min / shape.scale, 1.0 / shape.scale])
    p = np.polynomial.Polynomial([0.0])
    xp = np.polynomial.Polynomial([1.0])
    for a in coefficients:
        xp = xp * x
        p = p + float(a) * xp
    c = np.zeros(shape.order + 1)
    c[: p.coef.size] = p.coef
    return c


def peak_clamp(coefficients: np.ndarray, shape: IrcShape, u_top: float) -> float:
    """Where the fitted curve should go flat: its highest point on ``[t_min, u_top]``."""
    grid = np.linspace(shape.t_min, u_top, 2001)
    x = (grid - shape.t_min) / shape.scale
    f = np.zeros_like(x)
    xp = np.ones_like(x)
    for a in coefficients:
        xp = xp * x
        f = f + a * xp
    return float(grid[int(np.argmax(f))])


def to_irc(coefficients: np.ndarray, shape: IrcShape) -> PolynomialIrc:
    """The ``PolynomialIrc`` of a fit (``u_max`` = the clamp, the range the polynomial holds for)."""
    return PolynomialIrc(tuple(float(c) for c in to_polynomial(coefficients, shape)), u_max=shape.clamp)
