from __future__ import annotations

import math

import numpy as np
import pytest

from fesdash.science.metrics import compute_metrics, mode_at_resolution, stimulation_smoothness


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
                                "settling_time_s", "window_s", "stimulation_std_percent",
                                "stimulation_activity_percent", "stimulation_at_zero_fraction",
                                "stimulation_at_ceiling_fraction"}
    # without the stimulation the smoothness figures are unknown, not 0
    assert m.stimulation_std_percent is None and m.to_json()["stimulation_at_zero_fraction"] is None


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


# --------------------------------------------------------------- smoothness of the stimulation (issue 12)


def test_smoothness_of_a_tick_to_tick_square_wave_between_zero_and_the_ceiling():
    # 0, C, 0, C, ... over n ticks (n even): p = 0 or 100 % half the time each. Sample std
    # 50 sqrt(n / (n - 1)); every tick-to-tick change is 100 %, so the RMS change is 100 %.
    n, ceiling = 500, 90.0
    s = np.tile([0.0, ceiling], n // 2)
    sm = stimulation_smoothness(s, ceiling)
    assert sm.std_percent == pytest.approx(50.0 * math.sqrt(n / (n - 1)), rel=1e-12)
    assert sm.activity_percent == pytest.approx(100.0, rel=1e-12)
    assert sm.at_zero_fraction == 0.5 and sm.at_ceiling_fraction == 0.5


def test_smoothness_of_a_slow_square_wave_counts_only_its_edges():
    # 25 ticks at 20 % of the ceiling, 25 ticks at the ceiling, 8 periods (400 ticks, 15 edges of 80 %):
    # RMS change = 80 sqrt(15 / 399); std of a two-level signal = 40 sqrt(n / (n - 1)); none at 0
    ceiling = 60.0
    s = np.tile(np.r_[np.full(25, 0.2 * ceiling), np.full(25, ceiling)], 8)
    sm = stimulation_smoothness(s, ceiling)
    assert sm.activity_percent == pytest.approx(80.0 * math.sqrt(15 / 399), rel=1e-12)
    assert sm.std_percent == pytest.approx(40.0 * math.sqrt(400 / 399), rel=1e-12)
    assert sm.at_zero_fraction == 0.0 and sm.at_ceiling_fraction == 0.5


def test_smoothness_of_a_sine_against_its_closed_forms():
    # p = 50 + A sin(w k h) over whole periods: std A / sqrt(2) (times sqrt(n / (n - 1))); the tick-to-tick
    # change is 2 A sin(w h / 2) cos(w (k + 1/2) h); over the n - 1 changes of whole periods the squared
    # cosines sum to n / 2 - cos^2(w h / 2) (the full periods' n / 2 less the change that would wrap round)
    h, period, amp, ceiling = 0.01, 0.5, 30.0, 80.0
    n = int(round(4 * period / h))
    k = np.arange(n)
    w = 2 * math.pi / period
    s = ceiling * (50.0 + amp * np.sin(w * k * h)) / 100.0
    sm = stimulation_smoothness(s, ceiling)
    assert sm.std_percent == pytest.approx(amp / math.sqrt(2) * math.sqrt(n / (n - 1)), rel=1e-9)
    rms = 2 * amp * math.sin(w * h / 2) * math.sqrt((n / 2 - math.cos(w * h / 2) ** 2) / (n - 1))
    assert sm.activity_percent == pytest.approx(rms, rel=1e-9)
    assert sm.activity_percent == pytest.approx(math.sqrt(2) * amp * math.sin(w * h / 2), rel=5e-3)
    assert sm.at_zero_fraction == 0.0 and sm.at_ceiling_fraction == 0.0


def test_fractions_of_a_clipped_sine_at_zero_and_at_the_ceiling():
    # s = clip(C (0.5 + 0.8 sin), 0, C): at 0 where sin <= -0.625, at >= 99 % where sin >= 0.6125; the
    # fraction of a period where sin >= a is (pi - 2 asin a) / (2 pi)
    ceiling, n = 100.0, 200_000
    x = np.sin(2 * np.pi * np.arange(n) / n * 10)
    s = np.clip(ceiling * (0.5 + 0.8 * x), 0.0, ceiling)
    sm = stimulation_smoothness(s, ceiling)
    frac = lambda a: (math.pi - 2 * math.asin(a)) / (2 * math.pi)  # noqa: E731
    assert sm.at_zero_fraction == pytest.approx(frac(0.625), abs=1e-4)
    assert sm.at_ceiling_fraction == pytest.approx(frac(0.49 / 0.8), abs=1e-4)


def test_smoothness_is_relative_to_each_ticks_ceiling_and_skips_unknown_ticks():
    # always half the present ceiling, which the clinician lowers: nothing moved relative to it
    ceiling = np.r_[np.full(50, 80.0), np.full(50, 40.0)]
    s = 0.5 * ceiling
    s[-1] = np.nan                                    # the last tick of an aborted run is not known
    sm = stimulation_smoothness(s, ceiling)
    assert sm.std_percent == pytest.approx(0.0, abs=1e-12) and sm.activity_percent == pytest.approx(0.0)
    assert sm.at_zero_fraction == 0.0 and sm.at_ceiling_fraction == 0.0
    assert stimulation_smoothness(s, 0.0) is None and stimulation_smoothness(np.full(3, np.nan), 50.0) is None


def test_compute_metrics_takes_the_smoothness_on_the_window_only():
    # a chattering transient before 2 s, then a steady square wave 0 / C every tick on [2, 7]
    t = np.arange(0, 7.001, 0.01)
    ref = np.full_like(t, 10.0)
    ceiling = 90.0
    s = np.where(np.arange(t.size) % 2 == 0, 0.0, ceiling)
    s[t < 2.0 - 1e-9] = 45.0
    m = compute_metrics(t, ref, ref, (2.0, 7.0), stimulation=s, ceiling=ceiling)
    inside = s[t >= 2.0 - 1e-9]
    n = inside.size                                   # 501 ticks: 251 at 0 (even indices), 250 at C
    assert m.stimulation_at_zero_fraction == pytest.approx(np.sum(inside == 0.0) / n)
    assert m.stimulation_at_ceiling_fraction == pytest.approx(1.0 - m.stimulation_at_zero_fraction)
    assert m.stimulation_activity_percent == pytest.approx(100.0)
    q = np.sum(inside == 0.0) / n                     # two-level std: 100 sqrt(q (1 - q) n / (n - 1))
    assert m.stimulation_std_percent == pytest.approx(100 * math.sqrt(q * (1 - q) * n / (n - 1)))
    j = m.to_json()
    assert j["stimulation_activity_percent"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="stimulation"):
        compute_metrics(t, ref, ref, (2.0, 7.0), stimulation=s[:-1], ceiling=ceiling)
