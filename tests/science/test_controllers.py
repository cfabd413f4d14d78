"""The controllers behind the one protocol: names, parameters, ceiling, anti-windup, the observer feed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fesdash.science.controllers import (
    CONTROLLER_NAMES,
    Controller,
    ControllerError,
    make_controller,
)
from fesdash.science.plant import Plant
from fesdash.science.references import StepReference
from tests.science._control_helpers import linear_model, paper_spec

H = 0.01


def test_names_and_protocol():
    assert set(CONTROLLER_NAMES) == {"hybrid-adrc", "hybrid-adrc-paper", "ladrc", "pid", "pid-plain"}
    model = paper_spec().model
    for name in CONTROLLER_NAMES:
        c = make_controller(name, H)
        assert isinstance(c, Controller)
        c.reset(StepReference(10.0), model, 90.0)
        u = c.step(0.0, 0.0, 0.0)
        assert 0.0 <= u <= 90.0
        assert c.name == name and isinstance(c.parameters, dict)
    assert all(math.isnan(x) for x in make_controller("pid", H).observer_state)


@pytest.mark.parametrize("name, params, field", [
    ("nope", None, "controller"),
    ("pid", {"kq": 1.0}, "kq"),
    ("pid", {"kp": -1.0}, "kp"),
    ("pid", {"ki": "fast"}, "ki"),
    ("pid-plain", {"reference_feedforward": True}, "reference_feedforward"),
    ("hybrid-adrc", {"eso": "quadratic"}, "eso"),
    ("hybrid-adrc", {"wo": math.inf}, "wo"),
    ("hybrid-adrc-paper", {"preview": "yes"}, "preview"),
    ("ladrc", {"k01": 0.0}, "k01"),
])
def test_bad_parameters_are_refused_by_name(name, params, field):
    with pytest.raises(ControllerError, match=field):
        make_controller(name, H, params)


def _run(controller, model, ceiling_at, reference=10.0, seconds=12.0, plant_model=None):
    """Closed loop on the noiseless plant with a ceiling that changes over time (the gate's clamp)."""
    plant = Plant(plant_model or model, H)
    controller.reset(StepReference(reference), model, ceiling_at(0.0))
    y, applied = 0.0, 0.0
    ys, us = [], []
    for k in range(int(seconds / H)):
        t = k * H
        controller.set_ceiling(ceiling_at(t))
        u = controller.step(t, y, applied)
        assert u <= ceiling_at(t) + 1e-12
        applied = min(max(u, 0.0), ceiling_at(t))
        ys.append(y)
        us.append(applied)
        y = plant.step(applied)
    return np.array(ys), np.array(us)


def _naive_pid(kp, ki, kd, tf, model, ceiling_at, seconds=12.0):
    """Textbook PID with no anti-windup (the integrator keeps integrating against the clamp)."""
    plant = Plant(model, H)
    i = d = 0.0
    y = y_prev = 0.0
    ys = []
    for k in range(int(seconds / H)):
        t = k * H
        e = 10.0 - y
        d = tf / (tf + H) * d - kd / (tf + H) * (y - y_prev)
        v = kp * e + i + d
        i += H * ki * e
        y_prev = y
        u = min(max(model.irc.inverse_scalar(max(v, 0.0)), 0.0), ceiling_at(t))
        ys.append(y)
        y = plant.step(u)
    return np.array(ys)


def test_pid_anti_windup_recovers_from_saturation():
    model = linear_model()                         # f(u) = u: the ceiling is a force limit
    ceiling = lambda t: 4.0 if t < 6.0 else 100.0  # noqa: E731  the target is out of reach for 6 s
    gains = {"kp": 4.44, "ki": 3.33, "kd": 2.22, "tf_s": 0.05}
    ys, _ = _run(make_controller("pid", H, gains), model, ceiling)
    after = ys[int(6.0 / H):]
    overshoot = (after.max() - 10.0) / 10.0
    naive = _naive_pid(4.44, 3.33, 2.22, 0.05, model, ceiling)[int(6.0 / H):]
    naive_overshoot = (naive.max() - 10.0) / 10.0
    assert naive_overshoot > 0.5                   # the windup the test would see without the remedy
    assert overshoot < 0.15
    assert abs(ys[-1] - 10.0) < 0.05


def _gate_clamp_run(name, feed_applied):
    """A gate clamp of 4 (force) for 6 s that the controller is not told about (its ceiling stays 100);
    the controller is fed either what the gate applied (the protocol) or its own command."""
    model = linear_model(tau_s=0.1)
    plant = Plant(model, H)
    c = make_controller(name, H)
    c.reset(StepReference(10.0), model, 100.0)
    y = applied = last_u = 0.0
    ys = []
    for k in range(int(14.0 / H)):
        t = k * H
        u = c.step(t, y, applied if feed_applied else last_u)
        last_u = u
        applied = min(max(u, 0.0), 4.0 if t < 6.0 else 100.0)
        ys.append(y)
        y = plant.step(applied)
    return c, np.array(ys)


@pytest.mark.parametrize("name", ["hybrid-adrc", "ladrc"])
def test_adrc_fed_the_applied_value_does_not_wind_up_against_the_gate(name):
    controller, ys = _gate_clamp_run(name, feed_applied=True)
    held = ys[int(5.0 / H):int(6.0 / H)]
    assert np.all(np.abs(held - 4.0) < 0.05)       # pinned at the clamp's force
    overshoot = (ys[int(6.0 / H):].max() - 10.0) / 10.0
    _, naive = _gate_clamp_run(name, feed_applied=False)
    naive_overshoot = (naive[int(6.0 / H):].max() - 10.0) / 10.0
    assert overshoot < 0.2
    assert naive_overshoot > 2 * overshoot + 0.2    # the windup the observer would see otherwise
    assert abs(ys[-1] - 10.0) < 0.05
    z1, _, _ = controller.observer_state
    assert z1 == pytest.approx(ys[-1], abs=0.05)


def test_pid_plain_commands_stimulation_directly():
    model = linear_model()
    c = make_controller("pid-plain", H, {"kp": 2.0, "ki": 0.0, "kd": 0.0})
    c.reset(StepReference(10.0), model, 100.0)
    assert c.step(0.0, 4.0, 0.0) == pytest.approx(12.0)        # kp e, in device units
    c.reset(StepReference(10.0), model, 5.0)
    assert c.step(0.0, 0.0, 0.0) == 5.0                        # saturated at the ceiling it was told


def test_hybrid_adrc_output_goes_through_the_inverse_irc():
    model = paper_spec().model
    c = make_controller("hybrid-adrc", H)
    c.reset(StepReference(10.0), model, 90.0)
    for k in range(200):
        u = c.step(k * H, 0.0, 0.0)
    # held at zero force for 2 s the command saturates at the force the ceiling allows
    assert model.irc.force_scalar(u) == pytest.approx(model.irc.f_max_n, rel=1e-6)
    assert u <= model.irc.t_max + 1e-9


def test_design_controller_uses_the_published_values_for_the_paper_preset():
    from fesdash.science.controllers import design_controller
    from fesdash.science.controllers.hybrid_adrc import ADRC_DEFAULTS

    c = design_controller("hybrid-adrc-paper", paper_spec().model, H)
    p = c.parameters
    assert (p["td_r"], p["beta1"], p["beta2"], p["beta3"], p["k01"], p["k02"]) == (1e6, 40, 50, 100, 1.5, 0.8)
    assert (p["eso_alpha"], p["eso_delta"], p["delayed_input"]) == (0.01, 0.3, True)
    assert ADRC_DEFAULTS["b0"] is None          # b = the identified model's b0 at reset
