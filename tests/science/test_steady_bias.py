"""No steady bias under the station gate's slew limit (issue 12, docs/benchmarks.md "Steady bias").

The gate clips rises only, so a command with tick-to-tick jitter (the paper's input noise behind a
delay) comes out lower on average. An observer-based loop must treat that shortfall as what it is, a
disturbance, and cancel it: in a steady state of the linear ESO, ``E[w] - E[u_eso] = k01 (r - E[y]) / b0``,
so the steady error is 0 exactly when the ESO is told the command the law gave, and ``b0 / k01`` times the
mean shortfall when it is told the clipped value. The references here are the closed form (a mean error
of 0) and, for what the observer is told under a clamp it does not know, the participant's true force.
"""

from __future__ import annotations

import numpy as np
import pytest

from fesdash.devices.participants import load_participant
from fesdash.science.closed_loop import simulate_trial
from fesdash.science.controllers import make_controller
from fesdash.science.participant import SimulatedParticipant
from fesdash.science.references import StepReference
from tests.science._control_helpers import paper_spec

H = 0.01
SLEW_PER_S = 400.0          # the station gate's default for the virtual stimulator (0-100 % in 0.25 s)
SEEDS = range(6)
#: What the tuner designs for each preset's true model through the gate (``design_parameters(..., slew_per_s
#: =400)``, the preset's tolerated maximum as the ceiling), fixed here so that the test does not hang on
#: the tuner; the slow test below runs the design itself.
DESIGNED = {"fast": {"td_r": 3764.0, "wo": 17.44, "wc": 5.858},
            "sigmoid": {"td_r": 5846.0, "wo": 12.2, "wc": 5.849}}


def _step_errors(preset: str, parameters: dict) -> tuple[float, float]:
    """(mean over the seeds of the signed error on [4, 7] s, mean over the seeds of mean |e| on [2, 7] s)
    of a 10 N step through the gate's slew limit. [4, 7] leaves out the tail of the step's transient, so
    that a signed mean measures the steady state only."""
    spec = load_participant(preset)
    signed, mean_abs = [], []
    for seed in SEEDS:
        run = simulate_trial(make_controller("hybrid-adrc", H, parameters), StepReference(10.0), spec, 7.0, H,
                             seed=seed, slew_per_s=SLEW_PER_S)
        e = run.reference_n - run.force_n
        signed.append(float(np.mean(e[run.t_s >= 4.0 - 1e-9])))
        mean_abs.append(run.metrics.mean)
    return float(np.mean(signed)), float(np.mean(mean_abs))


@pytest.mark.parametrize("preset", ["fast", "sigmoid"])
def test_hybrid_adrc_keeps_no_steady_bias_through_the_slew_limit(preset):
    # Before the fix (the ESO told the stimulation after the gate): mean signed error +0.22 N on `fast`
    # and +0.10 N on `sigmoid` (every seed positive: the force stays below the reference), mean |e|
    # 0.30 N on `fast`. Now: within +-0.03 N of 0 on average over the seeds.
    signed, mean_abs = _step_errors(preset, DESIGNED[preset])
    assert abs(signed) < 0.04
    if preset == "fast":
        assert mean_abs < 0.25


@pytest.mark.slow
def test_designed_from_the_true_fast_model_through_the_gate_there_is_no_steady_bias():
    from fesdash.science.tuning import design_parameters

    spec = load_participant("fast")
    params = design_parameters("hybrid-adrc", spec.model, H, tolerated_max=spec.tolerated_max,
                               slew_per_s=SLEW_PER_S)
    signed, mean_abs = _step_errors("fast", params)
    assert abs(signed) < 0.04
    assert mean_abs < 0.25


def test_a_clamp_the_controller_was_not_told_does_not_wind_the_observer_up():
    """The gate holds the stimulation at 50 (a ceiling the controller was not told) for 6 s, then lets go.
    The ESO is told what was applied while the gate did not raise the stimulation, so it keeps tracking
    the true force (it does not "see" a disturbance that is really the clamp), and once the clamp goes
    the step is taken without the overshoot of a wound-up observer."""
    spec = paper_spec(input_noise_std=0.0, sensor_noise_std=0.0)
    ctrl = make_controller("hybrid-adrc", H)
    ref = StepReference(10.0)
    ctrl.reset(ref, spec.model, 90.0)
    sim = SimulatedParticipant(spec, H, seed=0)
    cap, rise = 50.0, SLEW_PER_S * H
    applied = y = 0.0
    t_s, force, z1, z3 = [], [], [], []
    for k in range(int(round(12.0 / H)) + 1):
        t = k * H
        u = ctrl.step(t, y, applied)
        target = min(max(u, 0.0), cap if t < 6.0 else 90.0)
        applied = min(target, applied + rise)
        t_s.append(t)
        force.append(y)
        z1.append(ctrl.eso.z1)
        z3.append(ctrl.eso.z3)
        y = sim.step(applied).true_force_n
    t_s, force, z1, z3 = map(np.asarray, (t_s, force, z1, z3))
    held = (t_s >= 4.0) & (t_s < 6.0)
    f_cap = spec.model.irc.force_scalar(cap)
    assert f_cap < 8.0 and np.all(np.abs(force[held] - f_cap) < 0.3)       # the clamp held the force
    assert np.max(np.abs(z1[held] - force[held])) < 0.05                      # the observer followed it
    # the true total disturbance of the ESO's model at rest, -a1 F' - a0 F + b0 (f(u) - u_eso), is -a0 F
    # when it is told the truth (u_eso = f(u)); told the clamped-away command, it would drift far below
    assert np.max(np.abs(z3[held] + spec.model.lad.a0 * force[held])) < 0.5
    after = t_s >= 6.0
    assert np.max(force[after]) < 10.0 * 1.05
    assert abs(force[-1] - 10.0) < 0.05
