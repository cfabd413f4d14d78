"""Identification against the truth of simulated participants (issue 3, "Done when"). Seeds are fixed."""

from __future__ import annotations

import numpy as np
import pytest

from fesdash.devices.participants import load_participant, preset_names
from fesdash.science.identification import (
    FitRow,
    identification_experiment,
    identify,
    identify_irc,
    sine_sweep_experiment,
    step_experiment,
    tau_paper_rule,
)
from fesdash.science.identification.irc_fit import IrcFit, select_order
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel
from fesdash.science.participant import ParticipantSpec, SimulatedParticipant
from fesdash.science.plant import simulate

H = 0.01


def _record(spec: ParticipantSpec, u: np.ndarray, seed: int) -> np.ndarray:
    sp = SimulatedParticipant(spec, H, seed=seed)
    return np.array([sp.step(float(x)).force_n for x in u])


def _reachable_f_max(spec: ParticipantSpec) -> float:
    """The truth to compare with: the largest force within the tolerated range (an identification sees no
    intensity above it; for every preset but ``weaker`` this is the IRC's f_max)."""
    irc = spec.model.irc
    return irc.force_scalar(min(irc.t_max, spec.tolerated_max))


def _lad_t10(lad: Lad) -> float:
    t = np.arange(0, 5, 1e-5)
    return float(t[np.argmax(lad.step_response(t) >= 0.1 * lad.dc_gain)])


@pytest.fixture(scope="module")
def clean_results() -> dict:
    """Each preset with 0.1 N of sensor noise and no input disturbance, identified once."""
    out = {}
    for seed, name in enumerate(preset_names()):
        spec = load_participant(name).replace(input_noise_std=0.0, sensor_noise_std=0.1)
        u = identification_experiment(spec.tolerated_max, H)
        y = _record(spec, u, seed=100 + seed)
        out[name] = (spec, u, y, identify(u, y, H))
    return out


def test_experiments_are_bounded_and_shaped() -> None:
    steps = step_experiment(90, H)
    assert steps.max() == pytest.approx(90) and steps.min() == 0.0
    assert sorted(set(np.round(steps, 6))) == pytest.approx([0.0, 72.0, 81.0, 90.0])
    sweep = sine_sweep_experiment(90, H)
    assert sweep.max() == pytest.approx(90, abs=1e-6) and sweep.min() == 0.0
    full = identification_experiment(72.0, H)
    assert full.max() <= 72.0 and full.size == steps.size + sweep.size
    with pytest.raises(ValueError, match="levels"):
        step_experiment(90, H, levels=(0.5, 1.2))
    with pytest.raises(ValueError, match="tolerated_max"):
        sine_sweep_experiment(-1, H)


@pytest.mark.parametrize("name", ["paper", "weaker", "stronger", "longer-delay", "fast", "slow", "sigmoid"])
def test_full_identification_recovers_each_preset(clean_results: dict, name: str) -> None:
    spec, u, y, result = clean_results[name]
    true, found = spec.model, result.model
    assert abs(found.tau_s - true.tau_s) <= 0.020
    assert found.lad.a1 == pytest.approx(true.lad.a1, rel=0.05)
    assert found.lad.a0 == pytest.approx(true.lad.a0, rel=0.05)
    assert found.lad.b0 == found.lad.a0  # the gain convention: unit DC gain, the IRC carries the force
    assert found.irc.f_max_n == pytest.approx(_reachable_f_max(spec), rel=0.05)
    chosen = next(row for row in result.fit_table if row.order == result.order)
    assert chosen.adj_r2 >= (0.98 if name == "sigmoid" else 0.99)
    assert result.fit_percent >= 90.0
    assert result.n_validation == pytest.approx(0.2 * u.size, abs=1)


def test_paper_rule_overestimates_tau_by_the_lads_time_to_ten_percent(clean_results: dict) -> None:
    for name in ("paper", "longer-delay", "fast"):
        spec, _, _, result = clean_results[name]
        t10 = _lad_t10(spec.model.lad)
        assert result.tau_paper_rule_s == pytest.approx(spec.model.tau_s + t10, abs=0.025), name
    for name in preset_names():  # far off for every preset; the model-based estimate is not
        spec, _, _, result = clean_results[name]
        assert result.tau_paper_rule_s > spec.model.tau_s + 0.15, name
        assert abs(result.model.tau_s - spec.model.tau_s) <= 0.02
    assert _lad_t10(load_participant("paper").model.lad) == pytest.approx(0.43, abs=0.01)  # MATH.md s. 2


def test_paper_rule_on_a_noiseless_step() -> None:
    spec = load_participant("paper").replace(input_noise_std=0.0, sensor_noise_std=0.0)
    u = step_experiment(90, H, levels=(0.7,))
    y = _record(spec, u, 0)
    expected = 0.1 + _lad_t10(spec.model.lad)
    assert tau_paper_rule(u, y, H) == pytest.approx(expected, abs=H + 1e-9)
    assert tau_paper_rule(sine_sweep_experiment(90, H), y[:10], H) is None


def test_with_the_papers_input_disturbance() -> None:
    spec = load_participant("paper")  # paper.json as it is: input noise 13.5, sensor noise 0.05
    u = identification_experiment(spec.tolerated_max, H)
    result = identify(u, _record(spec, u, seed=7), H)
    found = result.model
    assert abs(found.tau_s - 0.1) <= 0.020
    assert found.lad.a1 == pytest.approx(2.0, rel=0.10)
    assert found.lad.a0 == pytest.approx(1.5, rel=0.10)
    assert found.irc.f_max_n == pytest.approx(spec.model.irc.f_max_n, rel=0.10)
    # the disturbance rightly lowers the mean force near saturation (MATH.md section 4)
    assert found.irc.f_max_n < spec.model.irc.f_max_n


@pytest.mark.parametrize("label", ["paper#7", "longer-delay#9", "stronger#12", "paper#14"])
def test_the_delay_survives_fatigue_during_the_experiment(label: str) -> None:
    """Participants of the benchmark's population (fatigue on: the 99 s experiment takes their force gain
    down to about 0.6). The whole-record profile, whose model has no fatigue, fits best with no delay at
    all for these (it gave 10 to 15 ms for true delays of 97 to 188 ms); the rises after each onset keep
    their timing, and the delay is theirs. Harsher fatigue still defeats it (see docs/benchmarks.md)."""
    from fesdash.tools.bench_paper import draw_population

    drawn = dict(draw_population(15))[label]
    spec = ParticipantSpec.from_json(drawn)
    u = identification_experiment(spec.tolerated_max, H)
    y = _record(spec, u, seed=drawn["seed"] + 1)
    result = identify(u, y, H)
    assert result.details["tau_profile_s"] <= 0.01                      # what the profile alone says
    assert result.details["profile_overruled_by_onsets"] is True
    assert abs(result.model.tau_s - spec.model.tau_s) <= 0.025
    # without fatigue the profile is kept: the rule does not fire on a participant who does not tire
    fresh = identify(u, _record(spec.replace(fatigue=None), u, seed=drawn["seed"] + 1), H)
    assert fresh.details["profile_overruled_by_onsets"] is False
    assert abs(fresh.model.tau_s - spec.model.tau_s) <= 0.020


def test_table_one_figures_are_those_of_the_model_returned(clean_results: dict) -> None:
    _, u, y, result = clean_results["paper"]
    assert [row.order for row in result.fit_table] == [1, 2, 3, 4, 5]
    row = next(r for r in result.fit_table if r.order == result.order)
    n = result.n_train
    resid = y[:n] - simulate(result.model, u, H)[:n]
    assert row.rmse == pytest.approx(float(np.sqrt(np.mean(resid ** 2))), rel=0.02)
    ss_tot = float(np.sum((y[:n] - y[:n].mean()) ** 2))
    assert row.r2 == pytest.approx(1 - float(resid @ resid) / ss_tot, abs=1e-3)
    assert row.adj_r2 == pytest.approx(1 - (1 - row.r2) * (n - 1) / (n - row.order - 1), abs=1e-12)
    assert result.fit_table[0].rmse > 2 * row.rmse  # a straight line is visibly worse
    val = slice(n, None)
    y_hat = simulate(result.model, u, H)
    fit = 100 * (1 - np.linalg.norm(y[val] - y_hat[val]) / np.linalg.norm(y[val] - y[val].mean()))
    assert result.fit_percent == pytest.approx(fit, abs=1e-9)


def test_order_rule() -> None:
    def fit(order: int, rmse: float) -> IrcFit:
        return IrcFit(None, None, 0.0, FitRow(order, 0.0, 1 - rmse, rmse))

    assert select_order([fit(1, 3.4), fit(2, 2.6), fit(3, 2.0), fit(4, 1.86), fit(5, 1.85)]).row.order == 4
    assert select_order([fit(1, 1.0), fit(2, 1.0)]).row.order == 1
    assert select_order([fit(1, 0.3), fit(2, 0.2), fit(3, 0.1)]).row.order == 3


def test_result_json_is_the_session_sim_object_and_reloads(clean_results: dict) -> None:
    spec, _, _, result = clean_results["paper"]
    d = result.to_json()
    assert set(d) == {"tau", "tau_paper_rule", "irc", "lad"}
    assert set(d["irc"]) == {"kind", "order", "coefficients", "u_max", "t_min", "t_max", "f_max", "fit_table"}
    assert set(d["lad"]) == {"b0", "a1", "a0", "fit_percent"}
    assert len(d["irc"]["coefficients"]) == d["irc"]["order"] + 1
    assert set(d["irc"]["fit_table"][0]) == {"order", "r2", "adj_r2", "rmse"}
    assert HammersteinModel.from_json(d) == result.model
    # an identified model can be run as a virtual participant
    again = ParticipantSpec.from_json({**d, "tolerated_max": spec.tolerated_max})
    assert again.model == result.model


def test_quick_identification_recovers_a_weaker_irc_keeping_lad_and_tau(clean_results: dict) -> None:
    spec, _, _, full = clean_results["paper"]
    tired = spec.replace(model=spec.model.with_irc(spec.model.irc.scaled(0.8)))
    u = sine_sweep_experiment(tired.tolerated_max, H)
    y = _record(tired, u, seed=21)
    quick = identify_irc(u, y, H, full.model.lad, full.model.tau_s)
    assert quick.mode == "irc"
    assert quick.model.lad == full.model.lad and quick.model.tau_s == full.model.tau_s
    assert quick.model.irc.f_max_n == pytest.approx(0.8 * spec.model.irc.f_max_n, rel=0.05)
    assert full.model.irc.f_max_n == pytest.approx(spec.model.irc.f_max_n, rel=0.05)
    for x in (30.0, 50.0, 70.0):
        assert quick.model.irc.force_scalar(x) == pytest.approx(0.8 * spec.model.irc.force_scalar(x), abs=0.5)
    assert quick.fit_percent >= 90.0
    assert quick.tau_paper_rule_s is None  # a sweep has no steps from rest


def test_alignment_start_drops_the_extra_sample(clean_results: dict) -> None:
    spec, u, y, result = clean_results["fast"]
    # records of a loop that reads F(k h) at the tick that writes u[k]
    y_start = np.concatenate([[0.0], y[:-1]])
    shifted = identify(u, y_start, H, alignment="start")
    assert shifted.model.tau_s == pytest.approx(result.model.tau_s, abs=0.003)
    naive = identify(u, y_start, H)
    assert naive.model.tau_s == pytest.approx(result.model.tau_s + H, abs=0.005)


@pytest.mark.parametrize("u, y, kw, match", [
    (np.ones(500), np.ones(400), {}, "same length"),
    (np.ones(500), np.full(500, np.nan), {}, "NaN"),
    (-np.ones(500), np.ones(500), {}, "negative"),
    (np.ones(50), np.ones(50), {}, "too short"),
    (np.zeros(500), np.zeros(500), {}, "no stimulation"),
    (np.ones(500), np.ones(500), {"alignment": "middle"}, "alignment"),
    (np.ones(500), np.ones(500), {"validation_fraction": 0.95}, "validation_fraction"),
])
def test_bad_input_is_refused(u, y, kw, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        identify(u, y, H, **kw)


def test_noise_weights_follow_the_stimulation() -> None:
    """The weights see the input disturbance: large variance while stimulating on the steep part of the
    curve, sensor noise alone at rest; none at all when the noise is even."""
    from fesdash.science.identification.hammerstein import IrcShape
    from fesdash.science.identification.noise import curve_slope, noise_sqrt_weights

    shape = IrcShape(10.0, 80.0, 80.0, 2)
    coef = np.array([20.0, -5.0])  # f = 20 x - 5 x^2, x = (u - 10) / 80
    uu = np.array([0.0, 5.0, 10.0, 30.0, 50.0, 79.0, 85.0])
    x = (uu - 10.0) / 80.0
    expected = np.where((uu >= 10) & (uu < 80), (20.0 - 10.0 * x) / 80.0, 0.0)  # d/du of 20 x - 5 x^2
    np.testing.assert_allclose(curve_slope(uu, shape, coef), expected, rtol=1e-5, atol=1e-6)

    from fesdash.science.identification.hammerstein import FitRows, filtered_basis, solve

    spec = load_participant("paper")
    u = identification_experiment(spec.tolerated_max, H)
    rng = np.random.default_rng(0)
    lad, d = spec.model.lad, 10
    shape4 = IrcShape(16.33, 86.88, 86.88, 4)
    noisy = _record(spec, u, seed=3)
    fit = solve(filtered_basis(u, shape4, lad, H), d, noisy, FitRows(u.size))
    sw = noise_sqrt_weights(u, fit.residual, lad, shape4, fit.coefficients, d, H)
    assert sw is not None
    rest = (u == 0) & (np.concatenate([np.zeros(500), u[:-500]]) == 0)  # 5 s after any stimulation
    steep = (u > 40) & (u < 60)
    assert np.median(sw[rest]) > 5 * np.median(sw[steep])
    even = rng.normal(0, 0.1, u.size)
    fit_even = solve(filtered_basis(u, shape4, lad, H), d, even, FitRows(u.size))
    assert noise_sqrt_weights(u, fit_even.residual, lad, shape4, fit_even.coefficients, d, H) is None
