"""The extended state observer, third order for a second-order plant (paper eq. 10, MATH.md section 3).

    e   = z1 - y
    z1 <- z1 + h (z2 - beta1 g1(e))
    z2 <- z2 + h (z3 - beta2 g2(e) + b u_eso [- a0 z1 - a1 z2])
    z3 <- z3 + h (   - beta3 g3(e))

``g`` is ``fal`` (nonlinear ESO, Han) or the identity (linear ESO, Gao: ``beta = [3 wo, 3 wo^2, wo^3]``
puts the three continuous poles at ``-wo``; forward Euler puts them at ``1 - wo h``). ``b u`` enters the z2
line only. *Model-assisted* (optional): the bracketed nominal LAD terms of paper eq. 8 are in the z2 line,
so ``z3`` estimates only what the model does not explain; otherwise ``z3`` carries them too.

The input ``u_eso`` is the caller's business: the hybrid ADRC feeds its force command, delayed by tau
("Time Delay 2" of paper Fig. 6) so that input and delayed output are in step, and says which command
(its own, or what the gate applied) in ``controllers.hybrid_adrc``.
"""

from __future__ import annotations

from dataclasses import dataclass

from fesdash.science.adrc.fal import fal


@dataclass(frozen=True)
class EsoConfig:
    beta1: float
    beta2: float
    beta3: float
    b0: float
    period_s: float
    nonlinear: bool = False
    alpha1: float = 1.0        # fal exponents of g1, g2, g3 (used only when nonlinear)
    alpha2: float = 0.5
    alpha3: float = 0.25
    delta: float = 0.3
    a0: float = 0.0            # model terms (used only when model_assisted)
    a1: float = 0.0
    model_assisted: bool = False

    def __post_init__(self) -> None:
        for name in ("beta1", "beta2", "beta3", "b0", "period_s", "delta"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        for name in ("alpha1", "alpha2", "alpha3"):
            value = getattr(self, name)
            if not 0 < value <= 1.5:
                raise ValueError(f"{name}: must be in (0, 1.5], got {value!r}")


def linear_eso_config(wo: float, b0: float, period_s: float, *, a0: float = 0.0, a1: float = 0.0,
                      model_assisted: bool = False) -> EsoConfig:
    """Gao's bandwidth parametrisation: all three observer poles at ``-wo`` (rad/s)."""
    if not wo > 0:
        raise ValueError(f"wo: must be > 0, got {wo!r}")
    if wo * period_s >= 1.0:
        raise ValueError(f"wo: wo * period_s = {wo * period_s:.3g} must stay below 1 (forward-Euler poles "
                         "at 1 - wo h; 2 is the stability edge)")
    return EsoConfig(3.0 * wo, 3.0 * wo * wo, wo ** 3, b0, period_s, a0=a0, a1=a1,
                     model_assisted=model_assisted)


class ExtendedStateObserver:
    __slots__ = ("c", "h", "b1", "b2", "b3", "b0", "al1", "al2", "al3", "delta", "a0", "a1",
                 "nonlinear", "z1", "z2", "z3")

    def __init__(self, config: EsoConfig) -> None:
        c = config
        self.c = c
        self.h = c.period_s
        self.b1, self.b2, self.b3, self.b0 = c.beta1, c.beta2, c.beta3, c.b0
        self.al1, self.al2, self.al3, self.delta = c.alpha1, c.alpha2, c.alpha3, c.delta
        self.a0, self.a1 = (c.a0, c.a1) if c.model_assisted else (0.0, 0.0)
        self.nonlinear = c.nonlinear
        self.reset()

    def reset(self, z1: float = 0.0, z2: float = 0.0, z3: float = 0.0) -> None:
        self.z1, self.z2, self.z3 = float(z1), float(z2), float(z3)

    def step(self, y: float, u: float) -> tuple[float, float, float]:
        """One update with measurement ``y`` and input ``u`` (already delayed by the caller if wanted)."""
        z1, z2, z3, h = self.z1, self.z2, self.z3, self.h
        e = z1 - y
        if self.nonlinear:
            d = self.delta
            g1 = fal(e, self.al1, d) if self.al1 != 1.0 else e
            g2 = fal(e, self.al2, d)
            g3 = fal(e, self.al3, d)
        else:
            g1 = g2 = g3 = e
        self.z1 = z1 + h * (z2 - self.b1 * g1)
        self.z2 = z2 + h * (z3 - self.b2 * g2 + self.b0 * u - self.a0 * z1 - self.a1 * z2)
        self.z3 = z3 - h * self.b3 * g3
        return self.z1, self.z2, self.z3
