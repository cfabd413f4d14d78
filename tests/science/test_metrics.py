from __future__ import annotations

import math

import numpy as np
import pytest

from fesdash.science.metrics import compute_metrics, mode_at_resolution


def test_mode_rounds_to_a_hundredth_and_takes_the_smallest_on_ties():
    assert mode_at_resolution(np.array([0.104, 0.096, 0.30, 0.301, 0.5])) == pytest.approx(0.10)
    # 0.2 twice, 0.7 twice: tie -> the smaller
    assert mode_at_resolution(np.array([0.7, 0.2, 0.701, 0.199, 0.9])) == pytest.approx(0.2)
    assert mode_at_resolution(np.array([0.07])) == 0.07


def test_window_statistics_match_numpy_on_the_window_only():
    t = np.arange(0, 7.001, 0.01)
    ref = np.full_like(t, 10.0)
    rng = np.random.default_rng(1)
    force = 10.0 + rng.normal(0, 0.2, t.size)
    force[t < 2.0] = 0.0                       # the transient must not count
    m = compute_metrics(t, ref, force, (2.0, 7.0))
    inside = t >= 2.0 - 1e-9
    e = np.abs(ref[inside] - force[inside])
    assert m.max == pytest.approx(e.max())
    assert m.mean == pytest.approx(e.mean())
    assert m.std == pytest.approx(np.std(e, ddof=1))
    assert m.rmse == pytest.approx(math.sqrt(np.mean((ref[inside] - force[inside]) ** 2)))
    assert m.window_s == (2.0, 7.0)
    assert set(m.to_json()) == {"max", "mean", "mode", "std", "rmse", "overshoot", "rise_time_s",
                                "settling_time_s", "window_s"}


def test_step_figures_against_closed_forms():
    # first order y = A (1 - exp(-t/T)): rise 10 -> 90 % = T ln 9, 5 % settling = T ln 20, no overshoot
    T, A = 0.5, 10.0
    t = np.arange(0, 7.0 + 1e-9, 0.001)
    m = compute_metrics(t, np.full_like(t, A), A * (1 - np.exp(-t / T)), (2.0, 7.0))
    assert m.rise_time_s == pytest.approx(T * math.log(9), abs=2e-3)
    assert m.settling_time_s == pytest.approx(T * math.log(20), abs=2e-3)
    assert m.overshoot == 0.0
    # second order with zeta = 0.5: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %
    z, wn = 0.5, 4.0
    wd = wn * math.sqrt(1 - z * z)
    y = A * (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t)))
    m2 = compute_metrics(t, np.full_like(t, A), y, (2.0, 7.0))
    assert m2.overshoot == pytest.approx(100 * math.exp(-math.pi * z / math.sqrt(1 - z * z)), abs=0.05)


def test_no_step_figures_for_a_sine_and_bad_windows_are_refused():
    t = np.arange(0, 16.0, 0.01)
    ref = 7.5 * (1 - np.cos(2 * np.pi * t / 8))
    m = compute_metrics(t, ref, ref + 0.1, (2.0, 16.0))
    assert m.overshoot is None and m.rise_time_s is None and m.mean == pytest.approx(0.1)
    with pytest.raises(ValueError, match="window_s"):
        compute_metrics(t, ref, ref, (20.0, 30.0))
    with pytest.raises(ValueError, match="window_s"):
        compute_metrics(t, ref, ref, (5.0, 1.0))
