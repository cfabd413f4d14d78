"""Experiment designs for identification (paper sec. 2.2.2): input sequences, one value per period,
bounded by the participant's tolerated maximum from the max-voltage test.

- ``step_experiment``: steps of three amplitudes from rest (80, 90 and 100 % of the tolerated maximum), each
  followed by a rest. The steps from rest give the electromechanical delay (the paper's 10 % rule and the
  model-based estimate) and the LAD's transient. High steps rise fastest and, near the top of the curve
  where its slope is small, are the least disturbed by noise on the stimulation channel: with the paper's
  disturbance, steps at 55/75/95 % left the delay 30 ms off for 3 seeds in 30, 80/90/100 % for none.
- ``sine_sweep_experiment``: raised-cosine cycles ``u_max/2 (1 - cos(2 pi t / T))`` from 0 to the tolerated
  maximum, the period shortening from slow (recruitment over the whole range) to faster (dynamics), with a
  rest after each cycle. It is not fitted statically (a slow sine still lags by the LAD and the delay:
  MATH.md section 2); it feeds the joint Hammerstein fit.
- ``identification_experiment``: the two after each other, the sequence a full identification plays.
"""

from __future__ import annotations

import numpy as np

from fesdash.science.irc import check_number

DEFAULT_STEP_LEVELS = (0.8, 0.9, 1.0)
DEFAULT_SWEEP_PERIODS_S = (24.0, 16.0, 10.0, 6.0)


def _samples(seconds: float, period_s: float) -> int:
    return int(round(seconds / period_s))


def step_experiment(tolerated_max: float, period_s: float, *, levels: tuple[float, ...] = DEFAULT_STEP_LEVELS,
                    hold_s: float = 6.0, rest_s: float = 5.0, lead_s: float = 1.0) -> np.ndarray:
    """Rest ``lead_s``, then for each level (a fraction of ``tolerated_max``, in (0, 1]) a step held for
    ``hold_s`` followed by ``rest_s`` at zero."""
    top = check_number(tolerated_max, "tolerated_max", positive=True)
    h = check_number(period_s, "period_s", positive=True)
    for name, v in (("hold_s", hold_s), ("rest_s", rest_s), ("lead_s", lead_s)):
        check_number(v, name, non_negative=True)
    if not levels or any(not 0.0 < float(x) <= 1.0 for x in levels):
        raise ValueError(f"levels: fractions of the tolerated maximum in (0, 1], got {levels!r}")
    parts = [np.zeros(_samples(lead_s, h))]
    for level in levels:
        parts.append(np.full(_samples(hold_s, h), float(level) * top))
        parts.append(np.zeros(_samples(rest_s, h)))
    return np.concatenate(parts)


def sine_sweep_experiment(tolerated_max: float, period_s: float, *,
                          periods_s: tuple[float, ...] = DEFAULT_SWEEP_PERIODS_S, rest_s: float = 2.0,
                          lead_s: float = 1.0) -> np.ndarray:
    """Raised-cosine cycles from 0 to ``tolerated_max``, one per entry of ``periods_s``, each followed by a
    rest of ``rest_s``."""
    top = check_number(tolerated_max, "tolerated_max", positive=True)
    h = check_number(period_s, "period_s", positive=True)
    if not periods_s or any(float(p) < 10 * h for p in periods_s):
        raise ValueError(f"periods_s: cycle periods of at least 10 control periods, got {periods_s!r}")
    parts = [np.zeros(_samples(lead_s, h))]
    for period in periods_s:
        n = _samples(float(period), h)
        t = np.arange(n) * h
        parts.append(0.5 * top * (1.0 - np.cos(2.0 * np.pi * t / float(period))))
        parts.append(np.zeros(_samples(rest_s, h)))
    return np.clip(np.concatenate(parts), 0.0, top)


def identification_experiment(tolerated_max: float, period_s: float) -> np.ndarray:
    """The full identification run: the step experiment, then the sine sweep (about 92 s)."""
    return np.concatenate([step_experiment(tolerated_max, period_s),
                           sine_sweep_experiment(tolerated_max, period_s)])
