"""Tracking error statistics (paper Tables 2 to 5, MATH.md section 4).

On the steady-state window, of ``|e| = |reference - force|``: maximum, mean, mode and standard deviation,
as the paper reports them; plus RMSE (of ``e`` on the window) and, for a step, overshoot, rise time and
settling time (on the whole trial). The mode of a continuous quantity needs a resolution: ``|e|`` is
rounded to 0.01 N and the most frequent value is taken, the smallest on ties. The standard deviation is
the sample one (``n - 1``), as MATLAB's ``std``, which the paper most likely used.

Smoothness of the stimulation (not in the paper; issue 12): how the stimulation after the safety gate
moved on the same window, each tick's value in % of that tick's ceiling, ``p = 100 s / ceiling``:
``stimulation_std_percent`` (sample std of ``p``, as ``std``), ``stimulation_activity_percent`` (RMS of
the tick-to-tick change of ``p``), ``stimulation_at_zero_fraction`` (fraction of the window's ticks with
``s <= 0``) and ``stimulation_at_ceiling_fraction`` (with ``s >= 0.99 ceiling``). Accuracy alone can hide
a loop that chatters between 0 and the ceiling (the slow LAD filters it into a small force error); no
participant should get that, and these figures show it. They are None when the stimulation or a
positive ceiling is not given; ticks whose stimulation is not known (NaN, e.g. the last tick of an
aborted run) are left out.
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
#: A tick is "at the ceiling" from this fraction of it on (a ceiling reached through the inverse IRC's
#: rounding, or a gate that holds just below it, still counts).
AT_CEILING_FRACTION = 0.99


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
    stimulation_std_percent: float | None = None          # std of the stimulation, % of the ceiling
    stimulation_activity_percent: float | None = None     # RMS tick-to-tick change, % of the ceiling
    stimulation_at_zero_fraction: float | None = None     # fraction of the window's ticks at 0
    stimulation_at_ceiling_fraction: float | None = None  # fraction at >= 99 % of the ceiling

    def to_json(self) -> dict[str, Any]:
        def clean(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), 6)

        return {"max": clean(self.max), "mean": clean(self.mean), "mode": clean(self.mode),
                "std": clean(self.std), "rmse": clean(self.rmse), "overshoot": clean(self.overshoot),
                "rise_time_s": clean(self.rise_time_s), "settling_time_s": clean(self.settling_time_s),
                "window_s": [float(self.window_s[0]), float(self.window_s[1])],
                "stimulation_std_percent": clean(self.stimulation_std_percent),
                "stimulation_activity_percent": clean(self.stimulation_activity_percent),
                "stimulation_at_zero_fraction": clean(self.stimulation_at_zero_fraction),
                "stimulation_at_ceiling_fraction": clean(self.stimulation_at_ceiling_fraction)}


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


@dataclass(frozen=True)
class StimulationSmoothness:
    """The four smoothness figures of the module docstring, on one window."""

    std_percent: float
    activity_percent: float
    at_zero_fraction: float
    at_ceiling_fraction: float


def stimulation_smoothness(stimulation: np.ndarray,
                           ceiling: float | np.ndarray) -> StimulationSmoothness | None:
    """Smoothness of ``stimulation`` (the window's ticks, in order) against ``ceiling`` (one value, or one
    per tick); None when no tick is known or a ceiling is not a positive finite number."""
    s = np.asarray(stimulation, dtype=float)
    c = np.broadcast_to(np.asarray(ceiling, dtype=float), s.shape)
    known = np.isfinite(s)
    s, c = s[known], c[known]
    if s.size == 0 or not np.all(np.isfinite(c) & (c > 0.0)):
        return None
    p = 100.0 * s / c
    std = float(np.std(p, ddof=1)) if p.size > 1 else 0.0
    activity = float(np.sqrt(np.mean(np.diff(p) ** 2))) if p.size > 1 else 0.0
    return StimulationSmoothness(std, activity, float(np.mean(s <= 0.0)),
                                 float(np.mean(s >= AT_CEILING_FRACTION * c)))


def compute_metrics(t_s: np.ndarray, reference_n: np.ndarray, force_n: np.ndarray,
                    window_s: tuple[float, float], *, stimulation: np.ndarray | None = None,
                    ceiling: float | np.ndarray | None = None) -> TrackingMetrics:
    """The paper's statistics of ``|reference - force|`` on ``window_s`` (inclusive) and the step figures.

    Overshoot, rise and settling time are computed only when the reference is one step; otherwise None.
    ``stimulation`` (after the gate, one per tick of ``t_s``) and ``ceiling`` (the gate's, one value or one
    per tick) give the smoothness figures on the same window.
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
    smooth = None
    if stimulation is not None and ceiling is not None:
        stimulation = np.asarray(stimulation, dtype=float)
        if stimulation.shape != t_s.shape:
            raise ValueError("stimulation: must have one value per tick of t_s")
        ceiling_k = np.broadcast_to(np.asarray(ceiling, dtype=float), t_s.shape)
        smooth = stimulation_smoothness(stimulation[inside], ceiling_k[inside])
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
    sm = (None, None, None, None) if smooth is None else (
        smooth.std_percent, smooth.activity_percent, smooth.at_zero_fraction, smooth.at_ceiling_fraction)
    return TrackingMetrics(max=float(np.max(abs_e)), mean=float(np.mean(abs_e)),
                           mode=mode_at_resolution(abs_e), std=std, rmse=float(np.sqrt(np.mean(e * e))),
                           overshoot=overshoot, rise_time_s=rise, settling_time_s=settle,
                           window_s=(start, end), stimulation_std_percent=sm[0],
                           stimulation_activity_percent=sm[1], stimulation_at_zero_fraction=sm[2],
                           stimulation_at_ceiling_fraction=sm[3])
