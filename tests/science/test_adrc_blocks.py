"""The ADRC blocks on their own, against closed forms and plants with known disturbances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fesdash.science.adrc import (
    EsoConfig,
    ExtendedStateObserver,
    Nlsef,
    NlsefConfig,
    TrackingDifferentiator,
    fal,
    fhan,
    fhan_fsg,
    fhan_han2008,
    linear_eso_config,
)


def test_fhan_hans_two_published_forms_agree_to_1e12():
    rng = np.random.default_rng(42)
    worst = 0.0
    for _ in range(20000):
        r = 10 ** rng.uniform(-1, 6)
        h0 = 10 ** rng.uniform(-4, -1)
        scale = r * h0 * h0 * 10 ** rng.uniform(-2, 3)       # states around the linear zone and far out
        x1, x2 = rng.normal(0, scale), rng.normal(0, scale / h0)
        a, b, c = fhan(x1, x2, r, h0), fhan_han2008(x1, x2, r, h0), float(fhan_fsg(x1, x2, r, h0))
        worst = max(worst, abs(a - b) / r, abs(a - c) / r)
    assert worst <= 1e-12            # fhan is bounded by r: compare relative to it


def test_fhan_is_bounded_by_r_and_drives_towards_the_target():
    assert fhan(1.0, 0.0, 50.0, 0.01) == -50.0     # far above the target: full deceleration
    assert fhan(-1.0, 0.0, 50.0, 0.01) == 50.0
    assert fhan(0.0, 0.0, 50.0, 0.01) == 0.0


def test_td_settles_a_unit_step_in_about_2_sqrt_1_over_r_without_overshoot():
    r, h = 100.0, 1e-4
    td = TrackingDifferentiator(r, h)
    v1 = []
    for _ in range(int(0.5 / h)):
        v1.append(td.step(1.0)[0])
    v1 = np.array(v1)
    t = (np.arange(v1.size) + 1) * h
    settled = t[np.flatnonzero(np.abs(v1 - 1.0) > 1e-3)[-1] + 1]
    assert settled == pytest.approx(2 * math.sqrt(1 / r), rel=0.05)
    assert v1.max() <= 1.0 + 1e-9


def test_td_differentiates_a_sine():
    h = 1e-3
    td = TrackingDifferentiator(2000.0, h)
    errors = []
    for k in range(4000):
        t = (k + 1) * h
        _, v2, _ = td.step(math.sin(2 * t))
        if t > 1.0:
            errors.append(abs(v2 - 2 * math.cos(2 * (t - h))))
    assert max(errors) < 0.05


def test_fal_is_continuous_at_delta_and_linear_for_alpha_one():
    for alpha in (0.01, 0.25, 0.5, 0.75):
        d = 0.3
        assert fal(d, alpha, d) == pytest.approx(d ** alpha)
        assert fal(-d - 1e-12, alpha, d) == pytest.approx(-(d ** alpha))
        assert fal(0.1, alpha, d) == pytest.approx(0.1 / d ** (1 - alpha))
    assert fal(2.5, 1.0, 0.3) == 2.5 and fal(-0.1, 1.0, 0.3) == -0.1


def _error_map(eso: ExtendedStateObserver) -> np.ndarray:
    """The linear map z -> z_next with y = u = 0, column by column."""
    cols = []
    for i in range(3):
        z = [0.0, 0.0, 0.0]
        z[i] = 1.0
        eso.reset(*z)
        cols.append(eso.step(0.0, 0.0))
    return np.array(cols).T


@pytest.mark.parametrize("wo, h", [(20.0, 0.01), (50.0, 0.001), (5.0, 0.01)])
def test_linear_eso_poles_are_where_the_bandwidth_says(wo, h):
    eso = ExtendedStateObserver(linear_eso_config(wo, 1.5, h))
    coeffs = np.poly(_error_map(eso))              # characteristic polynomial
    np.testing.assert_allclose(coeffs, np.poly([1 - wo * h] * 3), atol=1e-12)
    # and the continuous ones: (s + wo)^3
    np.testing.assert_allclose(np.roots([1, 3 * wo, 3 * wo ** 2, wo ** 3]), [-wo] * 3, rtol=1e-4)


def test_linear_eso_refuses_a_bandwidth_past_the_euler_limit():
    with pytest.raises(ValueError, match="wo"):
        linear_eso_config(150.0, 1.0, 0.01)


def _double_integrator_with_disturbance(eso, disturbance, b0=2.0, h=1e-3, seconds=3.0, a0=0.0, a1=0.0):
    x1 = x2 = 0.0
    for k in range(int(seconds / h)):
        u = math.sin(3 * k * h)
        eso.step(x1, u)
        acc = b0 * u + disturbance - a0 * x1 - a1 * x2
        x1, x2 = x1 + h * x2 + 0.5 * h * h * acc, x2 + h * acc
    return eso, x1, x2


def test_linear_eso_estimates_a_constant_disturbance_and_the_states():
    eso = ExtendedStateObserver(linear_eso_config(40.0, 2.0, 1e-3))
    eso, x1, x2 = _double_integrator_with_disturbance(eso, 3.0)
    assert eso.z3 == pytest.approx(3.0, abs=0.02)
    assert eso.z1 == pytest.approx(x1, abs=1e-3) and eso.z2 == pytest.approx(x2, abs=0.02)


def test_fal_eso_estimates_a_constant_disturbance():
    cfg = EsoConfig(100.0, 300.0, 1000.0, b0=2.0, period_s=1e-3, nonlinear=True, alpha1=1.0, alpha2=0.5,
                    alpha3=0.25, delta=0.05)
    eso, _, _ = _double_integrator_with_disturbance(ExtendedStateObserver(cfg), -4.0, seconds=6.0)
    assert eso.z3 == pytest.approx(-4.0, abs=0.05)


def test_model_assisted_eso_leaves_only_the_unmodelled_part_to_z3():
    # plant x'' = -a0 x - a1 x' + b u + d: model-assisted z3 -> d; plain z3 -> d - a0 x - a1 x'
    a0, a1 = 1.5, 2.0
    ma = ExtendedStateObserver(linear_eso_config(40.0, 2.0, 1e-3, a0=a0, a1=a1, model_assisted=True))
    ma, _, _ = _double_integrator_with_disturbance(ma, 0.7, a0=a0, a1=a1, seconds=5.0)
    assert ma.z3 == pytest.approx(0.7, abs=0.02)
    # the plain z3 follows a time-varying total disturbance, with a lag of about 3 / wo: a fast observer
    plain = ExtendedStateObserver(linear_eso_config(300.0, 2.0, 1e-3))
    plain, x1, x2 = _double_integrator_with_disturbance(plain, 0.7, a0=a0, a1=a1, seconds=5.0)
    assert plain.z3 == pytest.approx(0.7 - a0 * x1 - a1 * x2, abs=0.05)


@pytest.mark.parametrize("alpha", [1.0, 0.75])
def test_nlsef_with_eso_rejects_a_known_disturbance(alpha):
    # x'' = b u + d with d = 5 unknown to the controller: the ESO estimates it, the NLSEF cancels it.
    h, b0, d = 1e-3, 2.0, 5.0
    eso = ExtendedStateObserver(linear_eso_config(60.0, b0, h))
    nlsef = Nlsef(NlsefConfig(k01=100.0, k02=20.0, alpha=alpha, delta=0.05, b0=b0))
    x1 = x2 = 0.0
    target = 1.0
    u = 0.0
    for _ in range(int(4.0 / h)):
        z1, z2, z3 = eso.step(x1, u)
        u = nlsef.control(target - z1, 0.0 - z2, z3)
        acc = b0 * u + d
        x1, x2 = x1 + h * x2 + 0.5 * h * h * acc, x2 + h * acc
    assert x1 == pytest.approx(target, abs=2e-3)
    assert eso.z3 == pytest.approx(d, abs=0.05)
    assert u == pytest.approx(-d / b0, abs=0.02)
