"""The one protocol every controller follows (DESIGN.md section 5), and what they share.

``reset(reference, model, ceiling)`` once per trial, then each tick ``step(t_s, measured_n, applied_last)
-> command`` (the stimulation in device units), where ``applied_last`` is what the safety gate let through on
the previous tick. ``set_ceiling`` tells the controller the gate's present ceiling, so that it saturates at
what the gate lets through instead of winding up against it (DESIGN.md section 3).

The hybrid controllers work in the force domain (paper Fig. 6): their command is a force ``w``, the inverse
IRC turns it into stimulation, and the applied stimulation is turned back into force through the IRC for
the observer (when the gate did not raise it; see ``hybrid_adrc``) and the anti-windup. ``ForceDomain``
holds that conversion and the saturation.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Protocol, runtime_checkable


class ControllerError(ValueError):
    """Bad controller name or parameter; the message names it."""


@runtime_checkable
class Controller(Protocol):
    name: str

    def reset(self, reference: Any, model: Any, ceiling: float) -> None: ...

    def step(self, t_s: float, measured_n: float, applied_last: float) -> float: ...

    def set_ceiling(self, ceiling: float) -> None: ...

    @property
    def observer_state(self) -> tuple[float, float, float]: ...

    @property
    def parameters(self) -> dict[str, Any]: ...


NAN3 = (math.nan, math.nan, math.nan)


class ForceDomain:
    """IRC conversions and the saturation of a force command to ``[0, f(ceiling)]`` (MATH.md section 3)."""

    __slots__ = ("irc", "ceiling", "w_max", "_force", "_inverse")

    def __init__(self, irc: Any, ceiling: float) -> None:
        self.irc = irc
        self._force = irc.force_scalar
        self._inverse = irc.inverse_scalar
        self.set_ceiling(ceiling)

    def set_ceiling(self, ceiling: float) -> None:
        if not (isinstance(ceiling, int | float) and math.isfinite(ceiling) and ceiling >= 0):
            raise ControllerError(f"ceiling: must be a finite number >= 0, got {ceiling!r}")
        self.ceiling = float(ceiling)
        # The force reachable under the ceiling: the running maximum of f on [0, ceiling], so that the
        # almost-flat, slightly decreasing stretch of the paper's polynomial cannot lower it.
        self.w_max = _envelope_max(self.irc, self.ceiling)

    def to_stimulation(self, w: float) -> tuple[float, float]:
        """Saturate the force command and map it through the inverse IRC: ``(w_sat, u_stim)``."""
        if w <= 0.0:
            return 0.0, 0.0
        if w > self.w_max:
            w = self.w_max
        u = self._inverse(w)
        return w, (u if u < self.ceiling else self.ceiling)

    def to_force(self, u: float) -> float:
        return self._force(u) if u > 0.0 else 0.0


@functools.lru_cache(maxsize=256)
def _envelope_max(irc: Any, ceiling: float, n: int = 400) -> float:
    """max of f over [0, ceiling], sampled finely (the IRC is smooth: 400 points are plenty); cached,
    because tuning resets thousands of controllers on the same IRC and ceiling."""
    force = irc.force_scalar
    return max(force(ceiling * i / n) for i in range(n + 1))


def check_number(params: dict, key: str, *, positive: bool = True, low: float | None = None,
                 high: float | None = None) -> float:
    value = params[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ControllerError(f"{key}: must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ControllerError(f"{key}: must be > 0, got {value!r}")
    if low is not None and value < low:
        raise ControllerError(f"{key}: must be >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ControllerError(f"{key}: must be <= {high}, got {value!r}")
    return float(value)


def check_bool(params: dict, key: str) -> bool:
    value = params[key]
    if not isinstance(value, bool):
        raise ControllerError(f"{key}: must be true or false, got {value!r}")
    return value


def merge_parameters(name: str, defaults: dict[str, Any], given: dict[str, Any] | None) -> dict[str, Any]:
    """Defaults overridden by ``given``; an unknown key is refused with its name."""
    params = dict(defaults)
    for key, value in (given or {}).items():
        if key not in defaults:
            known = ", ".join(sorted(defaults))
            raise ControllerError(f"{key}: not a parameter of {name!r} (known: {known})")
        params[key] = value
    return params
