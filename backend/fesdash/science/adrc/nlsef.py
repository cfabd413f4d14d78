"""Nonlinear state error feedback (paper eq. 13, MATH.md section 3).

``u0 = k01 fal(e1, alpha, delta) + k02 fal(e2, alpha, delta)`` with ``e1 = v1 - z1``, ``e2 = v2 - z2``;
``u = (u0 + a_ff - z3) / b``. With ``alpha = 1`` the law is linear (Gao's ``k01 = wc^2``, ``k02 = 2 wc``).
``a_ff`` is the optional reference acceleration (beyond the paper: the TD's ``fh`` or the reference's own
second derivative), and ``model_terms`` the nominal plant terms ``a0 z1 + a1 z2`` that a model-assisted
ESO keeps out of ``z3`` and the feedback must therefore cancel itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from fesdash.science.adrc.fal import fal


@dataclass(frozen=True)
class NlsefConfig:
    k01: float
    k02: float
    alpha: float = 1.0
    delta: float = 1.0
    b0: float = 1.0

    def __post_init__(self) -> None:
        for name in ("k01", "k02", "delta", "b0"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.alpha <= 1.5:
            raise ValueError(f"alpha_p: must be in (0, 1.5], got {self.alpha!r}")


class Nlsef:
    __slots__ = ("k01", "k02", "alpha", "delta", "inv_b0", "linear")

    def __init__(self, config: NlsefConfig) -> None:
        self.k01, self.k02 = config.k01, config.k02
        self.alpha, self.delta = config.alpha, config.delta
        self.inv_b0 = 1.0 / config.b0
        self.linear = config.alpha == 1.0

    def control(self, e1: float, e2: float, z3: float, a_ff: float = 0.0, model_terms: float = 0.0) -> float:
        """The force-domain command ``(u0 + a_ff + model_terms - z3) / b``."""
        if self.linear:
            u0 = self.k01 * e1 + self.k02 * e2
        else:
            u0 = self.k01 * fal(e1, self.alpha, self.delta) + self.k02 * fal(e2, self.alpha, self.delta)
        return (u0 + a_ff + model_terms - z3) * self.inv_b0
