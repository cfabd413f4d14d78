"""The linear activation dynamics (LAD): ``G_L(s) = b0 / (s^2 + a1 s + a0)`` (paper eq. 6).

The LAD turns the IRC's output ``w = f(u)`` into force. It is discretised exactly for a zero-order-held
input (the stimulator holds each intensity for one period): ``[Ad Bd; 0 1] = expm([A B; 0 0] h)`` with the
state ``x = (F, dF/dt)``, not by forward Euler (MATH.md section 1).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from fesdash.science.irc import ModelError, check_number

#: report key an identified LAD may carry; ignored on load.
REPORT_KEYS_LAD = frozenset({"fit_percent"})


@dataclass(frozen=True, slots=True)
class DiscreteLad:
    """The LAD at one period: ``x[k+1] = ad x[k] + bd w[k]``, ``F[k] = c . x[k]``, plain floats so that a
    plant can step it without numpy. ``ad`` is row-major ``((a11, a12), (a21, a22))``."""

    period_s: float
    ad: tuple[tuple[float, float], tuple[float, float]]
    bd: tuple[float, float]
    c: tuple[float, float]

    def transfer_function(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``(num, den)`` in descending powers of z of ``F(z) / W(z) = c (zI - ad)^-1 bd``."""
        (a11, a12), (a21, a22) = self.ad
        b1, b2 = self.bd
        c1, c2 = self.c
        den = (1.0, -(a11 + a22), a11 * a22 - a12 * a21)
        # c adj(zI - A) b, adj = [[z - a22, a12], [a21, z - a11]]
        n1 = c1 * b1 + c2 * b2
        n0 = c1 * (-a22 * b1 + a12 * b2) + c2 * (a21 * b1 - a11 * b2)
        return (0.0, n1, n0), den


@dataclass(frozen=True, slots=True)
class Lad:
    """``G_L(s) = b0 / (s^2 + a1 s + a0)``. Stable second order needs ``a1 > 0`` and ``a0 > 0``; ``b0 > 0``
    because stimulation never pulls the force negative. Unit DC gain (``b0 = a0``) is the convention of an
    identified model (MATH.md section 2); the type does not force it."""

    b0: float
    a1: float
    a0: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "b0", check_number(self.b0, "lad.b0"))
        object.__setattr__(self, "a1", check_number(self.a1, "lad.a1"))
        object.__setattr__(self, "a0", check_number(self.a0, "lad.a0"))
        if self.b0 <= 0:
            raise ModelError(f"lad.b0: must be > 0 (force rises with stimulation), got {self.b0!r}")
        if self.a0 <= 0:
            raise ModelError(f"lad.a0: must be > 0, else the LAD is unstable or not second order "
                             f"(a pole at or right of 0), got {self.a0!r}")
        if self.a1 <= 0:
            raise ModelError(f"lad.a1: must be > 0, else the LAD is unstable (poles on or right of the "
                             f"imaginary axis), got {self.a1!r}")

    @property
    def poles(self) -> tuple[complex, complex]:
        disc = cmath.sqrt(self.a1 * self.a1 - 4.0 * self.a0)
        return ((-self.a1 + disc) / 2.0, (-self.a1 - disc) / 2.0)

    @property
    def dc_gain(self) -> float:
        return self.b0 / self.a0

    @property
    def natural_frequency_rad_s(self) -> float:
        return float(np.sqrt(self.a0))

    @property
    def damping_ratio(self) -> float:
        return self.a1 / (2.0 * float(np.sqrt(self.a0)))

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Continuous ``(A, B, C)`` with state ``(F, dF/dt)``."""
        a = np.array([[0.0, 1.0], [-self.a0, -self.a1]])
        b = np.array([0.0, self.b0])
        c = np.array([1.0, 0.0])
        return a, b, c

    def discretize(self, period_s: float) -> DiscreteLad:
        """Exact zero-order-hold discretisation at ``period_s`` (matrix exponential)."""
        h = check_number(period_s, "period_s", positive=True)
        # e^(A h) = alpha0 I + alpha1 A (Cayley-Hamilton), written with the poles' mean m = -a1/2 and half
        # difference x = (l1 - l2) h / 2 so that it stays exact for repeated and nearly repeated poles:
        #   alpha1 = h e^(m h) sinh(x)/x,   alpha0 = e^(m h) (cosh x - m h sinh(x)/x).
        # Pure Python, a few microseconds (identification discretises thousands of trial LADs); the tests
        # check it against scipy's cont2discrete and ``discretize_expm``.
        a0, a1, b0 = self.a0, self.a1, self.b0
        m = -0.5 * a1
        x = 0.5 * h * cmath.sqrt(a1 * a1 - 4.0 * a0)
        if abs(x) < 1e-4:
            x2 = x * x
            sinhc = (1.0 + x2 / 6.0 + x2 * x2 / 120.0).real
            sinh_half_sq = (x2 / 4.0 * (1.0 + x2 / 48.0) ** 2).real  # sinh(x/2)^2 to O(x^6)
        else:
            sinhc = (cmath.sinh(x) / x).real
            sinh_half_sq = (cmath.sinh(0.5 * x) ** 2).real
        e = math.exp(m * h)
        alpha1 = h * e * sinhc
        alpha0 = e * (1.0 + 2.0 * sinh_half_sq) - m * h * e * sinhc  # cosh x = 1 + 2 sinh^2(x/2)
        one_minus_alpha0 = -math.expm1(m * h) - 2.0 * e * sinh_half_sq + m * h * e * sinhc
        ad11, ad12 = alpha0, alpha1
        ad21, ad22 = -a0 * alpha1, alpha0 - a1 * alpha1
        # Bd = A^-1 (Ad - I) B with B = (0, b0): (b0 (1 - alpha0) / a0, b0 alpha1)
        bd1 = one_minus_alpha0 * b0 / a0
        bd2 = alpha1 * b0
        return DiscreteLad(h, ((ad11, ad12), (ad21, ad22)), (bd1, bd2), (1.0, 0.0))

    def discretize_expm(self, period_s: float) -> DiscreteLad:
        """The same ZOH discretisation by the augmented matrix exponential (reference, slower)."""
        h = check_number(period_s, "period_s", positive=True)
        a, b, _ = self.state_space()
        m = np.zeros((3, 3))
        m[:2, :2] = a * h
        m[:2, 2] = b * h
        e = expm(m)
        ad = ((float(e[0, 0]), float(e[0, 1])), (float(e[1, 0]), float(e[1, 1])))
        return DiscreteLad(h, ad, (float(e[0, 2]), float(e[1, 2])), (1.0, 0.0))

    def with_poles_scaled(self, factor: float) -> Lad:
        """Poles multiplied by ``factor`` (faster > 1, slower < 1) at the same DC gain and damping:
        ``s^2 + factor a1 s + factor^2 a0``, ``b0`` scaled by ``factor^2``."""
        k = check_number(factor, "factor", positive=True)
        return Lad(self.b0 * k * k, self.a1 * k, self.a0 * k * k)

    def step_response(self, t_s: np.ndarray) -> np.ndarray:
        """Closed-form unit-step response (input w = 1 from t = 0), for a time grid."""
        t = np.asarray(t_s, dtype=float)
        p1, p2 = self.poles
        if abs(p1 - p2) < 1e-9 * (1.0 + abs(p1)):
            p = p1.real
            y = 1.0 - np.exp(p * t) * (1.0 - p * t)
        else:
            y = (1.0 + (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p1 - p2)).real
        return self.dc_gain * np.where(t > 0, y, 0.0)

    def to_json(self) -> dict:
        return {"b0": self.b0, "a1": self.a1, "a0": self.a0}

    @classmethod
    def from_json(cls, d: Any, key: str = "lad") -> Lad:
        if not isinstance(d, dict):
            raise ModelError(f"{key}: expected an object with b0, a1, a0, got {d!r}")
        unknown = sorted(set(d) - {"b0", "a1", "a0"} - REPORT_KEYS_LAD)
        if unknown:
            raise ModelError(f"{key}.{unknown[0]}: unknown key (the LAD is second order: b0, a1, a0)")
        for name in ("b0", "a1", "a0"):
            if name not in d:
                raise ModelError(f"{key}.{name}: missing")
        return cls(d["b0"], d["a1"], d["a0"])
