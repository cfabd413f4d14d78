"""Lateness statistics against numpy, and the pacers' deadlines (a few real milliseconds only)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from fesdash.runtime.loop import DeadlinePacer, LatenessStats, VirtualPacer, make_pacer


def test_percentiles_match_numpy_within_the_bin_resolution():
    rng = np.random.default_rng(3)
    samples = rng.lognormal(mean=np.log(2e-5), sigma=1.0, size=20000)
    stats = LatenessStats()
    for x in samples:
        stats.record(float(x))
    for q in (50, 90, 99):
        exact = float(np.percentile(samples, q))
        got = stats.percentile_s(q)
        assert exact <= got * 1.0001 and got <= exact * 1.05, q   # the upper edge of its 4.7 % bin
    assert stats.max_s == pytest.approx(samples.max())
    assert stats.to_json()["lateness_ms"]["mean"] == pytest.approx(samples.mean() * 1e3, rel=1e-3)


def test_overruns_are_counted_and_reset():
    stats = LatenessStats()
    stats.record(0.0)
    stats.record(0.02, overrun=True)
    assert stats.to_json()["overruns"] == 1 and stats.ticks == 2
    assert stats.percentile_s(50) == 0.0 and stats.percentile_s(100) == pytest.approx(0.02)
    stats.reset()
    assert stats.ticks == 0 and stats.percentile_s(99) == 0.0


def test_deadline_pacer_keeps_absolute_deadlines_and_hands_waiting_time_to_io():
    waits = []

    def io(timeout_s):
        waits.append(timeout_s)
        time.sleep(timeout_s)

    pacer = DeadlinePacer(0.002)
    pacer.start()
    ks = []
    for _ in range(25):
        k, lateness, overrun = pacer.wait(io)
        now = time.perf_counter()
        assert now >= pacer.t0 + k * 0.002            # never early
        assert lateness >= 0.0 and overrun == (lateness > 0.002)
        ks.append(k)
    assert ks == sorted(set(ks)) and ks[0] == 0       # strictly increasing (a loaded machine may skip)
    assert waits and all(w > 0 for w in waits)


def test_deadline_pacer_skips_missed_deadlines_instead_of_bursting():
    pacer = DeadlinePacer(0.002)
    pacer.start()
    pacer.wait(lambda t: None)
    time.sleep(0.011)                                 # a tick that took five periods
    k, lateness, overrun = pacer.wait(lambda t: None)
    assert overrun and lateness > 0.008
    k2, _, _ = pacer.wait(lambda t: None)
    assert k >= 5 and k2 > k                          # the missed deadlines were skipped, not replayed


def test_virtual_pacer_never_waits_and_still_takes_commands():
    calls = []
    pacer = make_pacer(0.01, 0.0)
    assert isinstance(pacer, VirtualPacer)
    pacer.start()
    out = [pacer.wait(calls.append) for _ in range(1000)]
    assert [k for k, _, _ in out] == list(range(1000)) and calls == [0.0] * 1000
    assert all(lat == 0.0 and not ov for _, lat, ov in out)


def test_speed_scales_the_wall_period():
    assert DeadlinePacer(0.01, speed=2.0).wall_period_s == pytest.approx(0.005)
    with pytest.raises(ValueError):
        DeadlinePacer(0.01, speed=0.0)
