"""Tracking error statistics (paper Tables 2 to 5, MATH.md section 4).

On the steady-state window, of ``|e| = |reference - force|``: maximum, mean, mode and standard deviation,
as the paper reports them; plus RMSE (of ``e`` on the window) and, for a step, overshoot, rise time and
settling time (on the whole trial). The mode of a continuous quantity needs a resolution: ``|e|`` is
rounded to 0.01 N and the most frequent value is taken, the smallest on ties. The standard deviation is
the sample one (``n - 1``), as MATLAB's ``std``, which the paper most likely used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Resolution of the mode (N).
MODE_RESOLUTION_N = 0.01
#: The settling band, as a fraction of the step: 5 %, because a 2 % band (0.2 N on a 10 N step) is inside
#: the force noise that the paper's input disturbance causes, and would never be "settled".
SETTLING_BAND = 0.05


@dataclass(frozen=True)
class TrackingMetrics:
    max: float
    mean: float
    mode: float
    std: float
    rmse: float
    overshoot: float | None          # percent of the step, steps only
    rise_time_s: float | None        # 10 % -> 90 % of the step, steps only
    settling_time_s: float | None    # from the step until |e| stays within 5 % of it, steps only
    window_s: tuple[float, float]

    def to_json(self) -> dict[str, Any]:
        def clean(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), 6)

        return {"max": clean(self.max), "mean": clean(self.mean), "mode": clean(self.mode),
                "std": clean(self.std), "rmse": clean(self.rmse), "overshoot": clean(self.overshoot),
                "rise_time_s": clean(self.rise_time_s), "settling_time_s": clean(self.settling_time_s),
                "window_s": [float(self.window_s[0]), float(self.window_s[1])]}


def mode_at_resolution(values: np.ndarray, resolution: float = MODE_RESOLUTION_N) -> float:
    """Most frequent value of ``values`` rounded to ``resolution``; the smallest one on ties."""
    if values.size == 0:
        return math.nan
    bins = np.rint(np.asarray(values, dtype=float) / resolution).astype(np.int64)
    uniq, counts = np.unique(bins, return_counts=True)   # uniq is sorted: argmax takes the smallest tie
    return round(float(uniq[int(np.argmax(counts))]) * resolution, 12)


def _step_shape(t_s: np.ndarray, reference_n: np.ndarray) -> tuple[float, float, float] | None:
    """(start time, initial value, final value) if the reference is a single step, else None."""
    jumps = np.flatnonzero(np.diff(reference_n) != 0.0)
    if jumps.size == 0 and reference_n.size and reference_n[0] != 0.0:
        return float(t_s[0]), 0.0, float(reference_n[0])     # a step at t = 0 from rest
    if jumps.size != 1:
        return None
    k = int(jumps[0]) + 1
    return float(t_s[k]), float(reference_n[0]), float(reference_n[-1])


def compute_metrics(t_s: np.ndarray, reference_n: np.ndarray, force_n: np.ndarray,
                    window_s: tuple[float, float]) -> TrackingMetrics:
    """The paper's statistics of ``|reference - force|`` on ``window_s`` (inclusive) and the step figures.

    Overshoot, rise and settling time are computed only when the reference is one step; otherwise None.
    """
    t_s = np.asarray(t_s, dtype=float)
    reference_n = np.asarray(reference_n, dtype=float)
    force_n = np.asarray(force_n, dtype=float)
    if not (t_s.shape == reference_n.shape == force_n.shape) or t_s.ndim != 1:
        raise ValueError("t_s, reference_n and force_n: must be 1-D arrays of the same length")
    start, end = float(window_s[0]), float(window_s[1])
    if not start <= end:
        raise ValueError(f"window_s: start must be <= end, got {window_s!r}")
    eps = 1e-9
    inside = (t_s >= start - eps) & (t_s <= end + eps)
    e = reference_n[inside] - force_n[inside]
    if e.size == 0:
        raise ValueError(f"window_s: {window_s!r} contains no sample")
    abs_e = np.abs(e)
    std = float(np.std(abs_e, ddof=1)) if abs_e.size > 1 else 0.0

    overshoot = rise = settle = None
    shape = _step_shape(t_s, reference_n)
    if shape is not None and shape[2] != shape[1]:
        t0, r0, r1 = shape
        amp = r1 - r0
        after = t_s >= t0
        ta, fa = t_s[after], force_n[after]
        rel = (fa - r0) / amp
        overshoot = max(0.0, float(np.max(rel)) - 1.0) * 100.0
        i10 = np.flatnonzero(rel >= 0.1)
        i90 = np.flatnonzero(rel >= 0.9)
        rise = float(ta[i90[0]] - ta[i10[0]]) if i10.size and i90.size else math.nan
        outside = np.flatnonzero(np.abs(rel - 1.0) > SETTLING_BAND)
        if outside.size == 0:
            settle = 0.0
        elif outside[-1] == ta.size - 1:
            settle = math.nan           # still outside the band at the end: never settled
        else:
            settle = float(ta[outside[-1] + 1] - t0)
    return TrackingMetrics(max=float(np.max(abs_e)), mean=float(np.mean(abs_e)),
                           mode=mode_at_resolution(abs_e), std=std, rmse=float(np.sqrt(np.mean(e * e))),
                           overshoot=overshoot, rise_time_s=rise, settling_time_s=settle,
                           window_s=(start, end))
