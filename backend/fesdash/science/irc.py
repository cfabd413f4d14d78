"""The isometric recruitment curve (IRC): the static block of the modified Hammerstein model.

Paper eq. 5 (MATH.md section 1): ``f(u) = 0`` below ``t_min``, a polynomial ``c0 + c1 u + ... + cq u^q``
between ``t_min`` and ``t_max``, ``f_max`` above. Real recruitment is an S-curve that a polynomial only
approximates, so there is also a logistic variant (DESIGN.md section 5).

Both curves give a vectorised ``force_n(u)`` and a fast scalar ``force_scalar(u)`` (plain floats: the plant
calls it every tick), and the inverse a hybrid ADRC needs to turn a force command into a stimulation
(paper Fig. 6). The inverse is taken on the *monotone envelope* (running maximum) of the curve: the paper
participant's polynomial is flat and slightly decreasing between u = 27.2 and 32.4, where root-finding on the
raw polynomial would jump about or fail. A force at or below 0 maps to 0 explicitly (no stimulation, no
force); a force at or above ``f_max`` maps to ``t_max``.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: keys of an identification report that a model file may carry; they are derived, so ignored on load.
REPORT_KEYS_IRC = frozenset({"order", "t_min", "t_max", "f_max", "fit_table"})

#: grid intervals of the inverse's lookup table (critical points are added to it).
_INVERSE_GRID = 1024


class ModelError(ValueError):
    """A model parameter or model file is impossible; the message starts with the key that is wrong
    (e.g. ``lad.a1: ...``). Shared by the model's parts (IRC, LAD, delay); re-exported by ``model``."""


def check_number(value: Any, key: str, *, positive: bool = False, non_negative: bool = False) -> float:
    """``value`` as a finite float, or a ``ModelError`` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(f"{key}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ModelError(f"{key}: must be finite, got {v!r}")
    if positive and v <= 0:
        raise ModelError(f"{key}: must be > 0, got {v!r}")
    if non_negative and v < 0:
        raise ModelError(f"{key}: must be >= 0, got {v!r}")
    return v


def _horner(coefficients: tuple[float, ...], u: float) -> float:
    acc = 0.0
    for c in reversed(coefficients):
        acc = acc * u + c
    return acc


@dataclass(frozen=True)
class PolynomialIrc:
    """Paper eq. 5 with ``coefficients = (c0, c1, ..., cq)`` (ascending powers, force in N).

    Derived, as MATH.md section 1 defines them for the paper participant: ``t_max`` is the polynomial's peak
    (its highest point on ``[0, u_max]``; ``u_max``, optional, bounds the range the polynomial is trusted on,
    e.g. the largest intensity an identification saw, and is needed when the polynomial has no peak),
    ``t_min`` the last zero crossing before the peak (0 if the polynomial is positive all the way), and
    ``f_max = p(t_max)``.
    """

    coefficients: tuple[float, ...]
    u_max: float | None = None
    _t_min: float = field(init=False, repr=False, compare=False)
    _t_max: float = field(init=False, repr=False, compare=False)
    _f_max: float = field(init=False, repr=False, compare=False)
    _grid_u: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _grid_p: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _grid_env: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _dcoefficients: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.coefficients, (str, bytes)) or not hasattr(self.coefficients, "__len__"):
            raise ModelError(f"irc.coefficients: expected a list of numbers, got {self.coefficients!r}")
        coeffs = tuple(check_number(c, f"irc.coefficients[{i}]") for i, c in enumerate(self.coefficients))
        while len(coeffs) > 1 and coeffs[-1] == 0.0:
            coeffs = coeffs[:-1]
        if len(coeffs) < 2:
            raise ModelError("irc.coefficients: need at least c0 and c1 (order >= 1)")
        object.__setattr__(self, "coefficients", coeffs)
        u_max = None if self.u_max is None else check_number(self.u_max, "irc.u_max", positive=True)
        object.__setattr__(self, "u_max", u_max)
        t_min, t_max, f_max = _polynomial_limits(coeffs, u_max)
        object.__setattr__(self, "_t_min", t_min)
        object.__setattr__(self, "_t_max", t_max)
        object.__setattr__(self, "_f_max", f_max)
        object.__setattr__(self, "_dcoefficients", tuple(k * c for k, c in enumerate(coeffs) if k > 0))
        self._build_inverse_table()

    # --- derived limits ------------------------------------------------------------------------------
    @property
    def order(self) -> int:
        return len(self.coefficients) - 1

    @property
    def t_min(self) -> float:
        return self._t_min

    @property
    def t_max(self) -> float:
        return self._t_max

    @property
    def f_max_n(self) -> float:
        return self._f_max

    # --- the curve -----------------------------------------------------------------------------------
    def force_n(self, u):
        """f(u) of paper eq. 5, vectorised (a float for a float)."""
        if np.ndim(u) == 0:
            return self.force_scalar(float(u))
        u = np.asarray(u, dtype=float)
        p = np.polynomial.polynomial.polyval(u, self.coefficients)
        out = np.where(u >= self._t_max, self._f_max, p)
        return np.where((u < self._t_min) | (u <= 0.0), 0.0, out)

    def force_scalar(self, u: float) -> float:
        """f(u) for one float, with no numpy: the per-tick path."""
        if u < self._t_min or u <= 0.0:
            return 0.0
        if u >= self._t_max:
            return self._f_max
        acc = 0.0
        for c in reversed(self.coefficients):
            acc = acc * u + c
        return acc

    # --- the inverse on the monotone envelope ----------------------------------------------------------
    def _build_inverse_table(self) -> None:
        # Grid on [t_min, t_max] plus the critical points inside, so that p is monotone on every interval
        # and the running maximum of the grid values is the exact envelope at the grid points.
        crit = _real_roots(self._dcoefficients)
        inner = [r for r in crit if self._t_min < r < self._t_max]
        grid = np.union1d(np.linspace(self._t_min, self._t_max, _INVERSE_GRID + 1), inner)
        p = np.polynomial.polynomial.polyval(grid, self.coefficients)
        p[0] = max(p[0], 0.0)
        p[-1] = self._f_max
        env = np.maximum.accumulate(p)
        object.__setattr__(self, "_grid_u", tuple(grid.tolist()))
        object.__setattr__(self, "_grid_p", tuple(p.tolist()))
        object.__setattr__(self, "_grid_env", tuple(env.tolist()))

    def inverse_scalar(self, force_n: float) -> float:
        """The smallest u with f(u) >= force_n (the monotone envelope's inverse), for one float.

        forces <= 0 -> 0 (no stimulation), forces >= f_max -> t_max. Elsewhere f(inverse(F)) = F to about
        1e-12 N: the table brackets the root on an interval where p is monotone, then safeguarded Newton.
        """
        if force_n <= 0.0:
            return 0.0
        if force_n >= self._f_max:
            return self._t_max
        env = self._grid_env
        j = bisect_left(env, force_n)
        if j == 0:
            return self._t_min
        gu = self._grid_u
        gp = self._grid_p
        lo = gu[j - 1]
        hi = gu[j]
        p_lo = gp[j - 1]
        p_hi = gp[j]
        x = lo + (force_n - p_lo) * (hi - lo) / (p_hi - p_lo) if p_hi > p_lo else hi
        coeffs = self.coefficients
        tol = 1e-12 * (1.0 + self._f_max)
        for _ in range(60):  # bounded; 2 or 3 iterations in practice
            fx = 0.0
            dfx = 0.0
            for c in reversed(coeffs):
                dfx = dfx * x + fx
                fx = fx * x + c
            fx -= force_n
            if -tol <= fx <= tol:
                break
            if fx < 0.0:
                lo = x
            else:
                hi = x
            x_new = x - fx / dfx if dfx > 0.0 else -1.0
            x = x_new if lo < x_new < hi else 0.5 * (lo + hi)
            if hi - lo <= 1e-15 * (1.0 + hi):
                break
        return x

    def inverse(self, force_n):
        """Vectorised ``inverse_scalar`` (a float for a float)."""
        if np.ndim(force_n) == 0:
            return self.inverse_scalar(float(force_n))
        flat = np.asarray(force_n, dtype=float).ravel()
        out = np.fromiter((self.inverse_scalar(f) for f in flat.tolist()), dtype=float, count=flat.size)
        return out.reshape(np.shape(force_n))

    # --- variants and JSON -----------------------------------------------------------------------------
    def scaled(self, gain: float) -> PolynomialIrc:
        """The same curve with its force multiplied by ``gain`` (fatigue, perturbed models for tuning):
        t_min and t_max stay, f_max scales."""
        g = check_number(gain, "gain", positive=True)
        return PolynomialIrc(tuple(c * g for c in self.coefficients), self.u_max)

    def to_json(self) -> dict:
        d: dict[str, Any] = {"kind": "polynomial", "coefficients": list(self.coefficients)}
        if self.u_max is not None:
            d["u_max"] = self.u_max
        return d


@dataclass(frozen=True)
class SigmoidIrc:
    """Logistic recruitment (DESIGN.md section 5): ``f(u) = f_max (s(u) - s(t_min)) / (1 - s(t_min))`` for
    ``u >= t_min``, 0 below, with ``s(u) = 1 / (1 + exp(-slope (u - u50)))``.

    ``f_max_n`` is the curve's asymptote; ``t_max`` is where f reaches 0.99 f_max. The curve keeps rising
    slowly beyond ``t_max``; the inverse never asks for more than ``t_max`` (forces above 0.99 f_max map to
    it), since the last percent of force would cost an unbounded intensity.
    """

    f_max_n: float
    u50: float
    slope: float
    t_min: float
    _s_min: float = field(init=False, repr=False, compare=False)
    _t_max: float = field(init=False, repr=False, compare=False)
    _f_top: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "f_max_n", check_number(self.f_max_n, "irc.f_max", positive=True))
        object.__setattr__(self, "u50", check_number(self.u50, "irc.u50"))
        object.__setattr__(self, "slope", check_number(self.slope, "irc.slope", positive=True))
        object.__setattr__(self, "t_min", check_number(self.t_min, "irc.t_min", non_negative=True))
        s_min = 1.0 / (1.0 + math.exp(-self.slope * (self.t_min - self.u50)))
        if s_min >= 0.999:
            raise ModelError("irc.t_min: lies on the saturated part of the sigmoid (t_min >= t_max)")
        s_top = s_min + 0.99 * (1.0 - s_min)
        t_max = self.u50 - math.log(1.0 / s_top - 1.0) / self.slope
        object.__setattr__(self, "_s_min", s_min)
        object.__setattr__(self, "_t_max", t_max)
        object.__setattr__(self, "_f_top", self.force_scalar(t_max))

    @property
    def t_max(self) -> float:
        return self._t_max

    def force_n(self, u):
        if np.ndim(u) == 0:
            return self.force_scalar(float(u))
        u = np.asarray(u, dtype=float)
        s = 1.0 / (1.0 + np.exp(-self.slope * (u - self.u50)))
        f = self.f_max_n * (s - self._s_min) / (1.0 - self._s_min)
        return np.where((u < self.t_min) | (u <= 0.0), 0.0, f)

    def force_scalar(self, u: float) -> float:
        if u < self.t_min or u <= 0.0:
            return 0.0
        z = -self.slope * (u - self.u50)
        s = 1.0 / (1.0 + math.exp(z)) if z < 700.0 else 0.0
        return self.f_max_n * (s - self._s_min) / (1.0 - self._s_min)

    def inverse_scalar(self, force_n: float) -> float:
        """Closed-form inverse; <= 0 -> 0, >= f(t_max) = 0.99 f_max -> t_max."""
        if force_n <= 0.0:
            return 0.0
        if force_n >= self._f_top:
            return self._t_max
        s = self._s_min + force_n * (1.0 - self._s_min) / self.f_max_n
        return self.u50 - math.log(1.0 / s - 1.0) / self.slope

    def inverse(self, force_n):
        if np.ndim(force_n) == 0:
            return self.inverse_scalar(float(force_n))
        f = np.asarray(force_n, dtype=float)
        fc = np.clip(f, 1e-300, self._f_top)
        s = self._s_min + fc * (1.0 - self._s_min) / self.f_max_n
        u = self.u50 - np.log(1.0 / s - 1.0) / self.slope
        return np.where(f <= 0.0, 0.0, np.where(f >= self._f_top, self._t_max, u))

    def scaled(self, gain: float) -> SigmoidIrc:
        g = check_number(gain, "gain", positive=True)
        return SigmoidIrc(self.f_max_n * g, self.u50, self.slope, self.t_min)

    def to_json(self) -> dict:
        return {"kind": "sigmoid", "f_max": self.f_max_n, "u50": self.u50, "slope": self.slope,
                "t_min": self.t_min}


Irc = PolynomialIrc | SigmoidIrc


def irc_from_json(d: Any, key: str = "irc") -> Irc:
    """An IRC from its JSON object (DESIGN.md section 5); errors name the key (``irc.slope: ...``)."""
    if not isinstance(d, dict):
        raise ModelError(f"{key}: expected an object, got {d!r}")
    kind = d.get("kind")
    if kind == "polynomial":
        allowed = {"kind", "coefficients", "u_max"} | REPORT_KEYS_IRC
        required = ("coefficients",)
    elif kind == "sigmoid":
        allowed = {"kind", "f_max", "u50", "slope", "t_min"} | (REPORT_KEYS_IRC - {"f_max", "t_min"})
        required = ("f_max", "u50", "slope", "t_min")
    else:
        raise ModelError(f"{key}.kind: expected 'polynomial' or 'sigmoid', got {kind!r}")
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise ModelError(f"{key}.{unknown[0]}: unknown key for a {kind} IRC")
    for name in required:
        if name not in d:
            raise ModelError(f"{key}.{name}: missing")
    try:
        if kind == "polynomial":
            coeffs = d["coefficients"]
            if not isinstance(coeffs, (list, tuple)):
                raise ModelError(f"irc.coefficients: expected a list of numbers, got {coeffs!r}")
            return PolynomialIrc(tuple(coeffs), d.get("u_max"))
        return SigmoidIrc(d["f_max"], d["u50"], d["slope"], d["t_min"])
    except ModelError as exc:
        raise _rekey(exc, key) from None


def _rekey(exc: ModelError, key: str) -> ModelError:
    msg = str(exc)
    if key != "irc" and msg.startswith("irc."):
        msg = key + msg[3:]
    return ModelError(msg)


def _real_roots(coefficients: tuple[float, ...] | list[float]) -> list[float]:
    if len(coefficients) < 2:
        return []
    roots = np.polynomial.polynomial.polyroots(np.asarray(coefficients, dtype=float))
    return sorted(float(r.real) for r in roots if abs(r.imag) <= 1e-9 * (1.0 + abs(r)))


def _polynomial_limits(coeffs: tuple[float, ...], u_max: float | None) -> tuple[float, float, float]:
    """(t_min, t_max, f_max) of the polynomial, MATH.md section 1, or a ModelError."""
    crit = [r for r in _real_roots([k * c for k, c in enumerate(coeffs) if k > 0])
            if r > 0.0 and (u_max is None or r < u_max)]
    candidates = list(crit)
    if u_max is not None:
        candidates.append(u_max)
    elif coeffs[-1] > 0:
        raise ModelError("irc.coefficients: the polynomial grows without bound (no peak to take as t_max); "
                         "give irc.u_max, the largest intensity it holds for")
    if not candidates:
        raise ModelError("irc.coefficients: the polynomial has no peak above u = 0")
    values = [_horner(coeffs, r) for r in candidates]
    best = max(range(len(candidates)), key=lambda i: values[i])
    t_max, f_max = candidates[best], values[best]
    if f_max <= 0.0:
        if u_max is not None:
            raise ModelError(f"irc.u_max: the polynomial gives no positive force on [0, {u_max}] "
                             "(t_min >= t_max)")
        raise ModelError("irc.coefficients: the polynomial gives no positive force (t_min >= t_max)")
    roots = [r for r in _real_roots(coeffs) if 0.0 <= r < t_max]
    # the last zero crossing before the peak; p > 0 on (t_min, t_max] (roots of even multiplicity at
    # which p only touches zero are crossings of no consequence: p >= 0 either side)
    t_min = roots[-1] if roots else 0.0
    if u_max is not None and u_max <= t_min:
        raise ModelError(f"irc.u_max: {u_max} is not above t_min = {t_min:.4g} (t_min >= t_max)")
    return float(t_min), float(t_max), float(f_max)
