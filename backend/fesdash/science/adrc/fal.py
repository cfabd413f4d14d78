"""Han's ``fal`` (paper eq. 11): a power law with a linear section near zero.

``fal(e, alpha, delta) = e / delta^(1 - alpha)`` for ``|e| <= delta``, else ``|e|^alpha sign(e)``: small
errors get a high gain, large ones a low one (``alpha < 1``); ``alpha = 1`` is the identity.
"""

from __future__ import annotations

import math


def fal(e: float, alpha: float, delta: float) -> float:
    if -delta <= e <= delta:
        return e / delta ** (1.0 - alpha)
    return math.copysign(abs(e) ** alpha, e)
