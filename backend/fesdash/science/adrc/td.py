"""The tracking differentiator (paper eq. 12, MATH.md section 3), second order.

``v1`` follows the target ``V0`` as fast as the acceleration bound ``r`` allows, without overshoot, and
``v2`` is its derivative: a smooth reference and its rate for the feedback, with ``fh`` as its second
derivative (used by the beyond-the-paper derivative feedforward).
"""

from __future__ import annotations

from fesdash.science.adrc.fhan import fhan


class TrackingDifferentiator:
    """``fh = fhan(v1 - V0, v2, r, h0); v1 += h v2; v2 += h fh``."""

    __slots__ = ("r", "h0", "period_s", "v1", "v2", "fh")

    def __init__(self, r: float, period_s: float, h0: float | None = None) -> None:
        if not r > 0:
            raise ValueError(f"td_r: must be > 0, got {r!r}")
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0, got {period_s!r}")
        self.r = float(r)
        self.period_s = float(period_s)
        self.h0 = float(period_s if h0 is None else h0)
        if self.h0 < self.period_s:
            raise ValueError(f"td_h0: must be >= the period {period_s} (Han: h0 >= h), got {h0!r}")
        self.reset(0.0)

    def reset(self, v1: float = 0.0, v2: float = 0.0) -> None:
        self.v1 = float(v1)
        self.v2 = float(v2)
        self.fh = 0.0

    def step(self, target: float) -> tuple[float, float, float]:
        """Advance one period towards ``target``; returns the new ``(v1, v2, fh)``."""
        fh = fhan(self.v1 - target, self.v2, self.r, self.h0)
        h = self.period_s
        self.v1 += h * self.v2
        self.v2 += h * fh
        self.fh = fh
        return self.v1, self.v2, fh
