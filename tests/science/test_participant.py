"""The simulated participant: file round trip, noise semantics, fatigue, tolerance, determinism."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from fesdash.science.irc import ModelError
from fesdash.science.participant import Fatigue, ParticipantSpec, SimulatedParticipant
from fesdash.science.plant import Plant
from tests.science._model_helpers import paper_json

H = 0.01


def _spec(**changes) -> ParticipantSpec:
    return ParticipantSpec.from_json(paper_json()).replace(**changes)


def test_paper_file_round_trips_exactly() -> None:
    d = paper_json()
    spec = ParticipantSpec.from_json(d)
    assert spec.to_json() == d
    assert spec.tolerated_max == 90 and spec.input_noise_std == 13.5 and spec.sensor_noise_std == 0.05
    assert spec.fatigue is None and spec.seed is None
    full = {**d, "fatigue": {"rate_per_s": 0.02, "recovery_per_s": 0.01, "floor": 0.4}, "seed": 7}
    assert ParticipantSpec.from_json(full).to_json() == full


def test_without_noise_equals_the_plant() -> None:
    spec = _spec(input_noise_std=0.0, sensor_noise_std=0.0)
    sp = SimulatedParticipant(spec, H)
    plant = Plant(spec.model, H)
    u = 50 + 30 * np.sin(np.arange(500) * 0.02)
    for x in u:
        r = sp.step(float(x))
        assert r.force_n == r.true_force_n == plant.step(float(x))


def test_deterministic_given_seed_and_seed_precedence() -> None:
    u = [60.0] * 5000  # past one noise block
    a = [SimulatedParticipant(_spec(), H, seed=3).step(x) for x in u[:1]]
    r1 = SimulatedParticipant(_spec(), H, seed=3)
    r2 = SimulatedParticipant(_spec(), H, seed=3)
    r3 = SimulatedParticipant(_spec(), H, seed=4)
    s1 = [r1.step(x).force_n for x in u]
    assert s1 == [r2.step(x).force_n for x in u]
    assert s1 != [r3.step(x).force_n for x in u]
    assert a[0].force_n == s1[0]
    r1.reset()
    assert [r1.step(x).force_n for x in u[:100]] == s1[:100]
    assert SimulatedParticipant(_spec(seed=9), H).seed == 9
    assert SimulatedParticipant(_spec(seed=9), H, seed=2).seed == 2


def test_input_disturbance_only_while_stimulation_is_on() -> None:
    sp = SimulatedParticipant(_spec(sensor_noise_std=0.0, input_noise_std=50.0), H, seed=1)
    assert all(sp.step(0.0).true_force_n == 0.0 for _ in range(500))
    on = [sp.step(40.0).true_force_n for _ in range(500)]
    assert np.std(np.diff(on)) > 0.01
    # and its statistics: the mean IRC output under N(0, 13.5) noise at u = 90 is the noisy-curve mean
    spec = _spec(sensor_noise_std=0.0)
    sp = SimulatedParticipant(spec, H, seed=2)
    f = np.array([sp.step(90.0).true_force_n for _ in range(30000)])
    rng_u = 90.0 + 13.5 * np.random.default_rng(0).standard_normal(400000)
    expected = float(np.mean(spec.model.irc.force_n(rng_u)))
    assert expected == pytest.approx(24.8, abs=0.1)  # MATH.md section 4
    assert np.mean(f[1000:]) == pytest.approx(expected, abs=0.15)


def test_sensor_noise_statistics_and_components() -> None:
    sp = SimulatedParticipant(_spec(input_noise_std=0.0, sensor_noise_std=0.1), H, seed=5)
    rs = [sp.step(0.0) for _ in range(20000)]
    noise = np.array([r.force_n - r.true_force_n for r in rs])
    assert np.std(noise) == pytest.approx(0.1, rel=0.03)
    assert abs(np.mean(noise)) < 0.005
    for r in rs[:50]:
        resultant = math.sqrt(r.force_x_n ** 2 + r.force_y_n ** 2 + r.force_z_n ** 2)
        assert resultant == pytest.approx(abs(r.force_n))


def test_fatigue_gain_follows_its_ode_and_floor() -> None:
    fat = Fatigue(rate_per_s=0.2, recovery_per_s=0.05, floor=0.3)
    spec = _spec(input_noise_std=0.0, sensor_noise_std=0.0, fatigue=fat)
    sp = SimulatedParticipant(spec, H)
    u = 45.0
    g = [sp.step(u).fatigue_gain for _ in range(20000)]
    # steady state of dg/dt = -rate (u/tol) g + rec (1 - g)
    g_ss = 0.05 / (0.05 + 0.2 * u / 90.0)
    assert g[-1] == pytest.approx(g_ss, rel=1e-3)
    # continuous-time solution at t = 5 s: exponential approach with rate k = rec + rate u / tol
    k = 0.05 + 0.2 * u / 90.0
    assert g[499] == pytest.approx(g_ss + (1 - g_ss) * math.exp(-k * 5.0), abs=2e-3)
    assert sp.step(0.0).true_force_n < spec.model.irc.force_scalar(u)
    strong = SimulatedParticipant(_spec(fatigue=Fatigue(2.0, 0.0, 0.3)), H)
    assert min(strong.step(90.0).fatigue_gain for _ in range(3000)) == 0.3
    recover = [sp.step(0.0).fatigue_gain for _ in range(2000)]
    assert recover[-1] > recover[0]


def test_wants_to_stop_above_tolerated_max() -> None:
    sp = SimulatedParticipant(_spec(), H)
    assert not sp.step(90.0).wants_to_stop
    assert sp.step(90.5).wants_to_stop
    assert not sp.step(30.0).wants_to_stop


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d.pop("tolerated_max"), "tolerated_max"),
    (lambda d: d.update(tolerated_max=0), "tolerated_max"),
    (lambda d: d.update(input_noise_std=-1), "input_noise_std"),
    (lambda d: d.update(sensor_noise_std=float("nan")), "sensor_noise_std"),
    (lambda d: d.update(fatigue={"rate_per_s": 0.1, "recovery_per_s": 0.1}), "fatigue.floor"),
    (lambda d: d.update(fatigue={"rate_per_s": 0.1, "recovery_per_s": 0.1, "floor": 1.5}), "fatigue.floor"),
    (lambda d: d.update(fatigue={"rate_per_s": -1, "recovery_per_s": 0.1, "floor": 0.5}),
     "fatigue.rate_per_s"),
    (lambda d: d.update(seed=1.5), "seed"),
    (lambda d: d.update(name="x"), "name"),
    (lambda d: d.update(tau=-0.01), "tau"),
    (lambda d: d["lad"].update(a0=-1), "lad.a0"),
])
def test_bad_participant_refused_naming_key(mutate, key: str) -> None:
    d = copy.deepcopy(paper_json())
    mutate(d)
    with pytest.raises(ModelError, match="^" + key):
        ParticipantSpec.from_json(d)
