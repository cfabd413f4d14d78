"""Han's time-optimal synthesis function ``fhan`` (Han 2009, IEEE TIE 56(3); MATH.md section 3).

``fhan(x1, x2, r, h0)`` is the acceleration, bounded by ``r``, that brings the discrete double integrator
``(x1, x2)`` to the origin fastest with step ``h0``; its first argument is state minus target. Three
implementations of the same function: ``fhan`` (the fast scalar one, branches of the 2009 form), ``fhan_fsg``
(the 2009 form written literally with ``fsg``, vectorised) and ``fhan_han2008`` (the earlier form of Han's
book, in the unscaled variables). They agree to rounding; the tests check it.
"""

from __future__ import annotations

import math

import numpy as np


def fhan(x1: float, x2: float, r: float, h0: float) -> float:
    """Fast scalar ``fhan`` (2009 form): ``d = r h0^2``, ``a0 = h0 x2``, ``y = x1 + a0``."""
    d = r * h0 * h0
    a0 = h0 * x2
    y = x1 + a0
    if -d < y < d:
        a = a0 + y
    else:
        a1 = math.sqrt(d * (d + 8.0 * abs(y)))
        a = a0 + math.copysign(0.5 * (a1 - d), y)
    if -d < a < d:
        return -r * a / d
    return -r if a > 0.0 else r


def _fsg(x, d):
    return (np.sign(x + d) - np.sign(x - d)) / 2.0


def fhan_fsg(x1, x2, r: float, h0: float):
    """``fhan`` exactly as Han (2009) writes it, with ``fsg(x, d) = (sign(x + d) - sign(x - d)) / 2``."""
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    d = r * h0 ** 2
    a0 = h0 * x2
    y = x1 + a0
    a1 = np.sqrt(d * (d + 8.0 * np.abs(y)))
    a2 = a0 + np.sign(y) * (a1 - d) / 2.0
    sy = _fsg(y, d)
    a = (a0 + y) * sy + a2 * (1.0 - sy)
    sa = _fsg(a, d)
    return -r * (a / d) * sa - r * np.sign(a) * (1.0 - sa)


def fhan_han2008(x1: float, x2: float, r: float, h0: float) -> float:
    """The earlier form (Han 2008, *Active Disturbance Rejection Control Technique*):

    ``d = r h0, d0 = h0 d, y = x1 + h0 x2, a0 = sqrt(d^2 + 8 r |y|)``;
    ``a = x2 + (a0 - d)/2 sign(y)`` if ``|y| > d0`` else ``x2 + y / h0``;
    ``fhan = -r sign(a)`` if ``|a| > d`` else ``-r a / d``.
    """
    d = r * h0
    d0 = h0 * d
    y = x1 + h0 * x2
    if abs(y) > d0:
        a0 = math.sqrt(d * d + 8.0 * r * abs(y))
        a = x2 + (a0 - d) / 2.0 * math.copysign(1.0, y)
    else:
        a = x2 + y / h0
    if abs(a) > d:
        return -r * math.copysign(1.0, a)
    return -r * a / d
