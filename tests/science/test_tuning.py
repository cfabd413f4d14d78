"""The robust tuner: it improves on its starting point, over the perturbed models, for every controller
with the same search; and it refuses what it cannot tune."""

from __future__ import annotations

import numpy as np
import pytest

from fesdash.science.controllers import make_controller
from fesdash.science.tuning import PERTURBATIONS, Objective, Perturbation, _space, design_parameters, tune
from tests.science._control_helpers import paper_spec

H = 0.01
FEW = (Perturbation(), Perturbation(irc_gain=0.7, tau_factor=1.5, pole_factor=0.8))


def test_perturbations_cover_the_issues_ranges():
    gains = {p.irc_gain for p in PERTURBATIONS}
    taus = {p.tau_factor for p in PERTURBATIONS}
    poles = {p.pole_factor for p in PERTURBATIONS}
    assert {0.7, 1.2} <= gains and 1.5 in taus and {0.8, 1.2} <= poles
    model = paper_spec().model
    worst = PERTURBATIONS[-1].apply(model)
    assert worst.tau_s == pytest.approx(0.15)
    assert worst.irc.f_max_n == pytest.approx(0.7 * model.irc.f_max_n)
    assert abs(worst.lad.poles[0]) == pytest.approx(0.8 * abs(model.lad.poles[0]))


@pytest.mark.parametrize("name", ["pid", "ladrc"])
def test_tune_improves_on_its_starting_point_over_the_perturbed_models(name):
    model = paper_spec().model
    result = tune(name, model, H, tolerated_max=90.0, budget=14, perturbations=FEW)
    objective = Objective(name, model, H, tolerated_max=90.0, input_noise_std=13.5, sensor_noise_std=0.05,
                          perturbations=FEW)
    x0, _, build = _space(name, model, H)
    start = objective(build(x0))
    again = objective(result.parameters)
    assert again == pytest.approx(result.cost_n, rel=0.02)   # the reported cost is the tuned one's
    assert again < start
    assert result.evaluations <= 14
    make_controller(name, H, result.parameters)              # a valid parameter set


def test_pid_starting_point_is_the_imc_rule_of_math_md():
    model = paper_spec().model
    x0, _, build = _space("pid", model, H)
    p = build(x0)
    assert (p["kp"], p["ki"], p["kd"]) == pytest.approx((4.44, 3.33, 2.22), abs=0.01)


def test_paper_preset_is_designed_with_the_published_values_and_bad_names_are_refused():
    model = paper_spec().model
    assert design_parameters("hybrid-adrc-paper", model, H) == {}
    with pytest.raises(ValueError, match="controller"):
        tune("hybrid-adrc-paper", model, H)


def test_objective_scales_references_the_model_cannot_reach():
    weak = paper_spec().model
    weak = weak.with_irc(weak.irc.scaled(0.6))        # f_max 15.9 N: the 15 N sine is out of reach
    objective = Objective("pid", weak, H, tolerated_max=80.0, input_noise_std=12.0, sensor_noise_std=0.05)
    (step, _), (sine, _) = objective.references
    assert step.amplitude == 10.0 and sine.amplitude == pytest.approx(0.8 * weak.f_max_n, abs=0.01)
    weaker = weak.with_irc(weak.irc.scaled(0.5))      # 8 N: the step too
    objective = Objective("pid", weaker, H, tolerated_max=80.0, input_noise_std=12.0, sensor_noise_std=0.05)
    assert objective.references[0][0].amplitude == pytest.approx(0.6 * weaker.f_max_n, abs=0.01)
    assert np.isfinite(objective({"kp": 4.0, "ki": 3.0, "kd": 2.0}))
