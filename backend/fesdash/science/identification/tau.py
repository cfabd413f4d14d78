"""The electromechanical delay, two ways (MATH.md section 2).

*The paper's rule*: time from stimulation onset to the force reaching 10 % of its maximum, on steps from
rest. On a second-order LAD it also counts the LAD's own time to 10 % (about 0.43 s on the paper
participant), so it overestimates tau; it is reported, not used.

*Model-based*: the delay ``d`` (in samples) that minimises the output error of the fitted model (LAD and
IRC refitted at each candidate), refined to a fraction of a sample by a parabola through the neighbouring
errors.
"""

from __future__ import annotations

import numpy as np

from fesdash.science.identification.hammerstein import FitRows, IrcShape
from fesdash.science.identification.lad_fit import OutputErrorFit, refine_output_error
from fesdash.science.lad import Lad


def step_onsets(u: np.ndarray, period_s: float, *, min_rest_s: float = 1.0,
                min_hold_s: float = 1.0) -> list[tuple[int, int]]:
    """``(onset, end)`` index pairs of steps from rest: ``u`` jumps from 0 to its held value after at least
    ``min_rest_s`` at 0, and stays for at least ``min_hold_s``."""
    rest = int(round(min_rest_s / period_s))
    hold = int(round(min_hold_s / period_s))
    on = u > 0.0
    out = []
    k = 1
    n = u.size
    while k < n:
        if on[k] and not on[k - 1] and k >= rest and not on[k - rest:k].any():
            end = k
            while end < n and on[end]:
                end += 1
            seg = u[k:end]
            if end - k >= hold and np.all(np.abs(seg[:hold] - seg[0]) <= 1e-9 * max(1.0, abs(seg[0]))):
                out.append((k, end))
            k = end
        k += 1
    return out


def tau_paper_rule(u: np.ndarray, force_n: np.ndarray, period_s: float,
                   fraction: float = 0.1) -> float | None:
    """The paper's 10 % rule, averaged over the steps from rest (None if the input has none): the time from
    onset to the force first reaching ``fraction`` of its maximum during the step, above the rest level.

    ``force_n[k]`` is the force at the end of the period in which ``u[k]`` was held, so a crossing at index
    ``j`` for an onset at ``k`` counts ``(j - k + 1)`` periods.
    """
    times = []
    # a centred moving average over +-40 ms: it does not move the crossing of a smooth rise, and keeps
    # sensor noise from crossing 10 % of a small step early or raising its maximum
    half = max(0, int(round(0.04 / period_s)))
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    smooth = np.convolve(np.asarray(force_n, dtype=float), kernel, mode="same")
    for k, end in step_onsets(u, period_s):
        baseline = float(np.mean(force_n[max(0, k - int(round(0.5 / period_s))):k]))
        seg = smooth[k:max(k + 1, end - half)] - baseline
        peak = float(np.max(seg))
        if peak <= 0:
            continue
        j = int(np.argmax(seg >= fraction * peak))
        times.append((j + 1) * period_s)
    return float(np.mean(times)) if times else None


class DelayProfile:
    """The output error of the fitted model as a function of the delay ``d`` (samples): at each candidate
    delay the LAD and the dead zone are fitted by output error (IRC coefficients by projection),
    warm-started from the nearest delay already fitted. Choosing the delay on this profile, rather than
    alternating "LAD at this delay, delay at this LAD", avoids creeping along the valley where a longer
    delay trades against a faster LAD."""

    def __init__(self, u: np.ndarray, y: np.ndarray, rows: FitRows, period_s: float, u_top: float,
                 lad: Lad, shape: IrcShape) -> None:
        self.u, self.y, self.rows, self.h, self.u_top = u, y, rows, period_s, u_top
        self.start = (lad, shape)
        self.results: dict[int, OutputErrorFit] = {}
        self.nfev = 0

    def at(self, d: int) -> OutputErrorFit:
        if d not in self.results:
            if self.results:
                near = min(self.results, key=lambda k: abs(k - d))
                lad, shape = self.results[near].lad, self.results[near].shape
            else:
                lad, shape = self.start
            # comparing delays needs the error to a fraction of a percent, not the optimum to 1e-9
            oe = refine_output_error(self.u, self.y, self.rows, self.h, d, shape, lad, self.u_top, rtol=1e-5,
                                     max_iterations=12)
            self.nfev += oe.nfev
            self.results[d] = oe
        return self.results[d]

    def search(self, max_delay: int, coarse: int, around: int | None = None) -> int:
        """A coarse grid over ``0..max_delay`` (or just ``around``), then an integer ternary search around
        its best point (the profile is unimodal near its minimum)."""
        if around is None:
            for d in range(0, max_delay + 1, coarse):
                self.at(d)
            best = min(self.results, key=lambda k: self.results[k].sse)
        else:
            best = int(np.clip(around, 0, max_delay))
            self.at(best)
        lo, hi = max(0, best - coarse + 1), min(max_delay, best + coarse - 1)
        while hi - lo > 3:
            m1 = lo + (hi - lo) // 3
            m2 = hi - (hi - lo) // 3
            if self.at(m1).sse <= self.at(m2).sse:
                hi = m2
            else:
                lo = m1
        for d in range(lo, hi + 1):
            self.at(d)
        return min(range(lo, hi + 1), key=lambda k: self.results[k].sse)


def subsample_minimum(d: int, e_minus: float | None, e_0: float, e_plus: float | None) -> float:
    """The minimum of the parabola through the errors at ``d - 1, d, d + 1`` (``d`` itself if a neighbour
    is missing or the parabola is not convex), within half a sample."""
    if e_minus is None or e_plus is None:
        return float(d)
    curv = e_minus - 2.0 * e_0 + e_plus
    if curv <= 0:
        return float(d)
    return d + float(np.clip(0.5 * (e_minus - e_plus) / curv, -0.5, 0.5))


def onset_windows(u: np.ndarray, period_s: float, max_delay: int, rows_limit: int,
                  rise_s: float = 0.6) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per step from rest (within the fitted rows): the row indices of its first ``max_delay`` samples +
    ``rise_s`` after onset (the rise), and those of the rest of the step (the hold)."""
    span = max_delay + int(round(rise_s / period_s))
    out = []
    for k, end in step_onsets(u, period_s):
        stop = min(end, rows_limit)
        if k + span < stop:
            out.append((np.arange(k, k + span), np.arange(k + span, stop)))
    return out


def onset_delay(prediction: np.ndarray, y: np.ndarray, windows: list[tuple[np.ndarray, np.ndarray]],
                max_delay: int, noise_floor: float = 1e-4,
                bounds: tuple[int, int] | None = None) -> tuple[int, float, np.ndarray]:
    """The delay that best fits the fitted model's rise to the measured one just after the steps from rest.

    ``prediction`` is the fitted model's force without delay. Each rise gets its own gain, so that the
    *timing* of the rise is fitted, not its size, and its own weight, the inverse of the residual variance
    over the rest of that step: the input disturbance blurs a step on the steep part of the recruitment
    curve far more than one near its top. Just after onset the force has just left rest and the
    disturbance (which acts only while stimulation is on) has had little time to build up, whereas over
    the whole record its slow wander biases the LAD by a few percent, and the delay of a whole-record fit
    trades against that. ``bounds`` (inclusive) restricts the delays chosen from. Returns (delay,
    sub-sample delay, weighted errors per delay).
    """
    weights = []
    for _, hold in windows:
        d0 = max_delay // 2
        p = prediction[hold - d0]
        g = float(p @ y[hold]) / max(float(p @ p), 1e-300)
        r = y[hold] - g * p
        weights.append(1.0 / max(float(np.var(r)), noise_floor))
    errors = np.empty(max_delay + 1)
    for d in range(max_delay + 1):
        total = 0.0
        for (w, _), weight in zip(windows, weights, strict=True):
            p = prediction[w - d] * (w >= d)
            yw = y[w]
            pp = float(p @ p)
            g = float(p @ yw) / pp if pp > 0 else 0.0
            r = yw - g * p
            total += weight * float(r @ r)
        errors[d] = total
    lo, hi = (0, max_delay) if bounds is None else (max(0, bounds[0]), min(max_delay, bounds[1]))
    d = lo + int(np.argmin(errors[lo:hi + 1]))
    e_m = errors[d - 1] if d > 0 else None
    e_p = errors[d + 1] if d < max_delay else None
    return d, subsample_minimum(d, e_m, errors[d], e_p), errors
