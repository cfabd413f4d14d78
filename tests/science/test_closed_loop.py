"""Closed-loop simulation, and the delayed-input ESO against the same gains without it (MATH.md s. 3)."""

from __future__ import annotations

import numpy as np
import pytest

from fesdash.runtime.gate import SafetyGate
from fesdash.science.closed_loop import simulate_trial
from fesdash.science.controllers import make_controller
from fesdash.science.references import SineReference, StepReference
from tests.runtime.doubles import RecordingStimulator
from tests.science._control_helpers import linear_spec, paper_spec

H = 0.01


@pytest.mark.parametrize("spec_name", ["paper", "linear"])
def test_delayed_input_eso_settles_where_the_same_gains_without_it_oscillate(spec_name):
    spec = paper_spec(input_noise_std=0.0, sensor_noise_std=0.0) if spec_name == "paper" else linear_spec(0.1)
    ripple = {}
    for delayed in (True, False):
        c = make_controller("ladrc", H, {"wc": 4.0, "wo": 20.0, "delayed_input": delayed})
        run = simulate_trial(c, StepReference(10.0), spec, 30.0, H, ceiling=100.0)
        last = run.force_n[run.t_s >= 25.0]
        ripple[delayed] = float(np.ptp(last))
        if delayed:
            assert run.metrics.overshoot < 2.0
            assert run.metrics.settling_time_s < 2.0
            assert abs(last[-1] - 10.0) < 1e-3
    assert ripple[True] < 1e-3
    assert ripple[False] > 0.1      # a sustained oscillation, still there after 25 s


def test_trial_record_shape_gate_and_determinism():
    spec = paper_spec()
    a = simulate_trial(make_controller("hybrid-adrc", H), StepReference(10.0), spec, 7.0, H, seed=3,
                       ceiling=60.0)
    b = simulate_trial(make_controller("hybrid-adrc", H), StepReference(10.0), spec, 7.0, H, seed=3,
                       ceiling=60.0)
    c = simulate_trial(make_controller("hybrid-adrc", H), StepReference(10.0), spec, 7.0, H, seed=4,
                       ceiling=60.0)
    assert a.t_s.size == 701 and a.t_s[-1] == pytest.approx(7.0)
    assert a.window_s == (2.0, 7.0)
    assert np.all(a.stimulation <= 60.0) and np.all(a.stimulation >= 0.0)
    np.testing.assert_array_equal(a.force_n, b.force_n)
    assert not np.array_equal(a.force_n, c.force_n)
    assert np.all(np.isfinite(a.z1)) and a.force_n[0] == 0.0
    assert a.metrics.to_json()["window_s"] == [2.0, 7.0]


class _Scripted:
    """A controller that plays a fixed list of commands, one per tick, and records what it was told was
    applied on the tick before."""

    observer_state = (float("nan"),) * 3

    def __init__(self, commands):
        self.commands, self.told = list(commands), []

    def reset(self, reference, model, ceiling):
        self.k = 0

    def step(self, t, measured, applied_last):
        self.told.append(applied_last)
        self.k += 1
        return self.commands[self.k - 1]


def test_the_slew_limit_clips_rises_like_the_stations_gate_and_never_falls():
    commands = [0.0, 80.0, 80.0, 80.0, 80.0, 10.0, 50.0, 120.0, 120.0, -5.0, 30.0, 33.0, 0.0, 55.0, 55.0,
                55.0, 55.0, 55.0, 55.0, 55.0, 55.0]
    ceiling, slew = 60.0, 400.0                       # 4 per tick at 100 Hz
    ctl = _Scripted(commands)
    run = simulate_trial(ctl, StepReference(1.0), paper_spec(), (len(commands) - 1) * H, H, seed=0,
                         ceiling=ceiling, slew_per_s=slew)
    # the reference: the station's own gate, fed the same commands on a 0-100 device
    gate = SafetyGate(RecordingStimulator(100.0), H, lambda *a, **k: None, slew_per_s=slew)
    gate.tolerated_max = ceiling
    expected = [gate.apply(c, k * H).written for k, c in enumerate(commands)]
    np.testing.assert_allclose(run.stimulation, expected, atol=1e-12)
    assert run.stimulation[1:5].tolist() == pytest.approx([4.0, 8.0, 12.0, 16.0])   # rises: 4 per tick
    assert run.stimulation[5] == 10.0                                              # a fall: at once
    assert ctl.told[1:] == pytest.approx(run.stimulation[:-1].tolist())   # the controller hears the truth
    unlimited = simulate_trial(_Scripted(commands), StepReference(1.0), paper_spec(), (len(commands) - 1) * H,
                               H, seed=0, ceiling=ceiling)
    assert unlimited.stimulation[1] == 60.0 and unlimited.stimulation[7] == 60.0


def test_hybrid_adrc_tracks_the_paper_participant_under_the_papers_disturbance():
    spec = paper_spec()                # input noise 13.5 (0.15 x 90), sensor noise 0.05 N
    step = simulate_trial(make_controller("hybrid-adrc", H), StepReference(10.0), spec, 7.0, H, seed=0)
    sine = simulate_trial(make_controller("hybrid-adrc", H), SineReference(15.0, 8.0), spec, 16.0, H, seed=0)
    assert step.stable and sine.stable
    assert step.metrics.mean <= 0.15 and step.metrics.max <= 0.8
    assert sine.metrics.mean <= 0.5


def test_the_papers_published_values_are_reported_not_hidden():
    # Our reading of the paper's values (fal ESO, b = 1.5) does not track on the paper participant: this
    # pins the fact so that the benchmark's statement about it stays true.
    spec = paper_spec(input_noise_std=0.0, sensor_noise_std=0.0)
    run = simulate_trial(make_controller("hybrid-adrc-paper", H), StepReference(10.0), spec, 7.0, H)
    assert run.metrics.mean > 1.0


def test_stability_verdict_loses_a_lost_reference_but_not_an_unreachable_one():
    spec = paper_spec(input_noise_std=0.0, sensor_noise_std=0.0)
    lost = simulate_trial(make_controller("pid", H, {"kp": 0.01, "ki": 0.0, "kd": 0.0}), StepReference(10.0),
                          spec, 7.0, H)
    assert not lost.stable
    # a ceiling that cannot give 20 N: the controller sits at it; large error, but not instability
    capped = simulate_trial(make_controller("hybrid-adrc", H), StepReference(20.0), spec, 7.0, H,
                            ceiling=50.0)
    assert capped.metrics.mean > 10.0 and np.mean(capped.stimulation[300:] >= 50.0) > 0.9
    assert capped.stable
