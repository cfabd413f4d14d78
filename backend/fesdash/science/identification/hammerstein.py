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
from fesdash.science.plant import filter_activation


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
class FitRows:
    """The rows fitted: the first ``n`` samples (the rest is held out), each weighted by ``sqrt_w**2``
    (None: all alike). Weights are the inverse of the force's noise variance, which the input disturbance
    makes far larger while stimulating than at rest (see ``noise.py``)."""

    n: int
    sqrt_w: np.ndarray | None = None

    @property
    def slice(self) -> slice:
        return slice(0, self.n)


@dataclass(frozen=True, slots=True)
class LinearFit:
    coefficients: np.ndarray  # a_1..a_q
    residual: np.ndarray      # on the rows fitted, weighted
    sse: float                # weighted sum of squares (what the fits minimise)
    sse_unweighted: float     # plain sum of squares (Table 1's figures)


def solve(filtered: np.ndarray, delay_samples: int, y: np.ndarray, rows: FitRows) -> LinearFit:
    """Weighted least squares of the fitted rows of ``y`` on the filtered basis delayed by
    ``delay_samples``; views, no copies (the output-error loop calls this thousands of times)."""
    n = min(rows.n, y.size)
    d = min(max(int(delay_samples), 0), n)
    a = filtered[:, : n - d]
    r = np.empty(n)
    r[:d] = y[:d]  # before the delay has passed, the model says rest
    if rows.sqrt_w is None:
        coef = normal_equations(a, y[d:n])
        r[d:] = y[d:n] - coef @ a
        sse = float(r @ r)
        return LinearFit(coef, r, sse, sse)
    s = rows.sqrt_w[:n]
    coef = normal_equations(a * s[d:], y[d:n] * s[d:])
    r[d:] = y[d:n] - coef @ a
    plain = float(r @ r)
    r *= s
    return LinearFit(coef, r, float(r @ r), plain)


def normal_equations(a: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares of ``y`` on the rows of ``a`` (``(p, n)``, p small) by the normal equations.

    The Gram matrix is formed with ``einsum`` rather than BLAS: on a shared 2-core machine a multithreaded
    BLAS call on these tall, thin matrices costs tens of milliseconds where a plain loop costs a fraction
    of one. The columns here are few and scaled to [0, 1], so the squared condition number is harmless.
    """
    gram = np.einsum("in,jn->ij", a, a)
    rhs = np.einsum("in,n->i", a, y)
    try:
        return np.linalg.solve(gram, rhs)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(a.T, y, rcond=None)[0]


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
