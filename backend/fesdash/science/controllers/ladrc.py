"""Linear ADRC (Gao 2003) by bandwidth, MATH.md section 3: the ``AdrcController`` with a linear ESO
(``beta = 3 wo, 3 wo^2, wo^3``) and linear feedback (``k01 = wc^2, k02 = 2 wc``), the delayed-input ESO,
and the reference's own derivatives instead of a TD."""

from __future__ import annotations

from typing import Any


def ladrc_parameters(wc: float, wo: float, *, delayed_input: bool = True,
                     derivative_feedforward: bool = False, preview: bool = False) -> dict[str, Any]:
    return {"td": False, "eso": "linear", "wo": float(wo), "nlsef": "linear", "wc": float(wc),
            "delayed_input": delayed_input, "derivative_feedforward": derivative_feedforward,
            "preview": preview}
