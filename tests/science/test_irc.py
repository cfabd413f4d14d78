"""The recruitment curve against closed forms and numpy's polynomial roots (MATH.md section 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fesdash.science.irc import ModelError, PolynomialIrc, SigmoidIrc, irc_from_json
from tests.science._model_helpers import paper_coefficients, paper_json


@pytest.fixture(scope="module")
def paper_irc() -> PolynomialIrc:
    return irc_from_json(paper_json()["irc"])


def test_paper_limits_match_math_md_and_polynomial_roots(paper_irc: PolynomialIrc) -> None:
    c = np.array(paper_coefficients())
    poly = np.polynomial.Polynomial(c)
    assert paper_irc.t_min == pytest.approx(16.33, abs=0.005)
    assert paper_irc.t_max == pytest.approx(86.88, abs=0.005)
    assert paper_irc.f_max_n == pytest.approx(26.54, abs=0.005)
    assert abs(poly(paper_irc.t_min)) < 1e-9
    assert abs(poly.deriv()(paper_irc.t_max)) < 1e-9
    assert paper_irc.f_max_n == pytest.approx(poly(paper_irc.t_max), abs=1e-12)


def test_force_is_zero_below_t_min_and_f_max_above_t_max(paper_irc: PolynomialIrc) -> None:
    for u in (-5.0, 0.0, 10.0, 16.3):
        assert paper_irc.force_scalar(u) == 0.0
    for u in (86.9, 90.0, 150.0):
        assert paper_irc.force_scalar(u) == paper_irc.f_max_n
    poly = np.polynomial.Polynomial(np.array(paper_coefficients()))
    for u in (17.0, 30.0, 55.5, 86.0):
        assert paper_irc.force_scalar(u) == pytest.approx(poly(u), abs=1e-12)


def test_vectorised_force_equals_scalar_path(paper_irc: PolynomialIrc) -> None:
    u = np.linspace(-10, 120, 2001)
    vec = paper_irc.force_n(u)
    scal = np.array([paper_irc.force_scalar(x) for x in u])
    np.testing.assert_allclose(vec, scal, rtol=0, atol=1e-12)
    assert isinstance(paper_irc.force_n(40.0), float)


def test_flat_stretch_is_really_non_monotone(paper_irc: PolynomialIrc) -> None:
    """The trap of MATH.md section 1 is in the curve we invert: a local max near 27.2, min near 32.4."""
    assert paper_irc.force_scalar(27.2) > paper_irc.force_scalar(30.0) > paper_irc.force_scalar(32.4)
    crit = np.polynomial.Polynomial(np.array(paper_coefficients())).deriv().roots().real
    np.testing.assert_allclose(np.sort(crit), [27.2227, 32.3526, 86.8756], atol=1e-3)
    # (MATH.md rounds these to 1.41 and 1.40 N; the polynomial gives 1.425 and 1.388 N)
    assert paper_irc.force_scalar(27.2227) == pytest.approx(1.4252, abs=1e-3)
    assert paper_irc.force_scalar(32.3526) == pytest.approx(1.3883, abs=1e-3)


def test_inverse_round_trip_on_whole_range_including_flat_stretch(paper_irc: PolynomialIrc) -> None:
    forces = np.concatenate([np.linspace(0.0, paper_irc.f_max_n, 20001), np.linspace(1.38, 1.43, 5001)])
    u = paper_irc.inverse(forces)
    back = paper_irc.force_n(u)
    assert np.max(np.abs(back - forces)) < 1e-9
    order = np.argsort(forces, kind="stable")
    assert np.all(np.diff(u[order]) >= 0)  # monotone envelope: larger force never needs less stimulation


def test_inverse_is_smallest_u_reaching_the_force(paper_irc: PolynomialIrc) -> None:
    """Independent reference: brute force on a fine grid of the raw polynomial."""
    grid = np.linspace(paper_irc.t_min, paper_irc.t_max, 400001)
    f = paper_irc.force_n(grid)
    for target in (0.5, 1.405, 1.4135, 1.42, 5.0, 20.0, 26.5):
        brute = grid[np.argmax(f >= target)]
        assert paper_irc.inverse_scalar(target) == pytest.approx(brute, abs=2e-4)
    # just above the local maximum the inverse jumps the flat stretch
    local_max = float(np.max(f[(grid > 25) & (grid < 29)]))
    assert paper_irc.inverse_scalar(local_max + 1e-6) > 32.4


def test_inverse_edges(paper_irc: PolynomialIrc) -> None:
    assert paper_irc.inverse_scalar(0.0) == 0.0
    assert paper_irc.inverse_scalar(-3.0) == 0.0
    assert paper_irc.inverse_scalar(1e-9) == pytest.approx(paper_irc.t_min, abs=1e-6)
    assert paper_irc.inverse_scalar(paper_irc.f_max_n) == paper_irc.t_max
    assert paper_irc.inverse_scalar(1000.0) == paper_irc.t_max
    np.testing.assert_array_equal(paper_irc.inverse(np.array([-1.0, 0.0, 99.0])), [0.0, 0.0, paper_irc.t_max])


def test_polynomial_with_u_max_and_no_peak() -> None:
    irc = PolynomialIrc((-10.0, 2.0), u_max=50.0)
    assert (irc.t_min, irc.t_max, irc.f_max_n) == pytest.approx((5.0, 50.0, 90.0))
    assert irc.inverse_scalar(45.0) == pytest.approx(27.5, abs=1e-12)
    with pytest.raises(ModelError, match=r"^irc.coefficients"):
        PolynomialIrc((-10.0, 2.0))


def test_scaled_multiplies_force_keeps_thresholds(paper_irc: PolynomialIrc) -> None:
    weak = paper_irc.scaled(0.8)
    assert weak.t_min == pytest.approx(paper_irc.t_min, abs=1e-9)
    assert weak.t_max == pytest.approx(paper_irc.t_max, abs=1e-9)
    assert weak.f_max_n == pytest.approx(0.8 * paper_irc.f_max_n)
    assert weak.force_scalar(60.0) == pytest.approx(0.8 * paper_irc.force_scalar(60.0))


def _logistic(u: float, slope: float, u50: float) -> float:
    return 1.0 / (1.0 + math.exp(-slope * (u - u50)))


def test_sigmoid_against_closed_form() -> None:
    irc = SigmoidIrc(f_max_n=30.0, u50=45.0, slope=0.15, t_min=15.0)
    s_min = _logistic(15.0, 0.15, 45.0)
    for u in (15.0, 30.0, 45.0, 60.0, 95.0):
        expected = 30.0 * (_logistic(u, 0.15, 45.0) - s_min) / (1 - s_min)
        assert irc.force_scalar(u) == pytest.approx(expected, rel=1e-12)
    assert irc.force_scalar(14.9) == 0.0
    assert irc.force_scalar(irc.t_max) == pytest.approx(0.99 * 30.0, rel=1e-12)
    forces = np.linspace(0, 0.99 * 30.0, 3001)
    np.testing.assert_allclose(irc.force_n(irc.inverse(forces)), forces, atol=1e-9)
    assert irc.inverse_scalar(29.9) == irc.t_max
    assert irc.inverse_scalar(0.0) == 0.0
    np.testing.assert_allclose(irc.inverse(forces[1:-1]), [irc.inverse_scalar(f) for f in forces[1:-1]],
                               atol=1e-9)
    assert irc.scaled(0.5).f_max_n == 15.0


@pytest.mark.parametrize("d", [
    {"kind": "polynomial", "coefficients": [-18.3, 2.199, -0.08703, 0.001403, -7.185e-6]},
    {"kind": "polynomial", "coefficients": [-4.0, 0.5], "u_max": 80.0},
    {"kind": "sigmoid", "f_max": 20.0, "u50": 50.0, "slope": 0.1, "t_min": 12.0},
])
def test_json_round_trip(d: dict) -> None:
    irc = irc_from_json(d)
    assert irc.to_json() == d
    assert irc_from_json(irc.to_json()) == irc


def test_report_keys_are_ignored() -> None:
    d = {"kind": "polynomial", "coefficients": [-4.0, 0.5, -0.001], "order": 2, "t_min": 1, "t_max": 2,
         "f_max": 3, "fit_table": []}
    irc = irc_from_json(d)
    assert irc.t_min == pytest.approx((0.5 - math.sqrt(0.25 - 0.016)) / 0.002, rel=1e-9)  # not the file's 1
    assert irc.t_max == pytest.approx(250.0, rel=1e-9)


@pytest.mark.parametrize("d, key", [
    ({"kind": "spline", "coefficients": [1, 2]}, "irc.kind"),
    ({"kind": "polynomial"}, "irc.coefficients"),
    ({"kind": "polynomial", "coefficients": [-1, 1, -0.01], "gain": 2}, "irc.gain"),
    ({"kind": "polynomial", "coefficients": [-1, float("nan"), -0.01]}, r"irc.coefficients\[1\]"),
    ({"kind": "polynomial", "coefficients": "abc"}, "irc.coefficients"),
    ({"kind": "polynomial", "coefficients": [-5.0, -1.0, -0.1]}, "irc.coefficients"),
    ({"kind": "polynomial", "coefficients": [-10, 2], "u_max": 3}, "irc.u_max"),
    ({"kind": "sigmoid", "f_max": -1, "u50": 50, "slope": 0.1, "t_min": 10}, "irc.f_max"),
    ({"kind": "sigmoid", "f_max": 20, "u50": 50, "slope": 0, "t_min": 10}, "irc.slope"),
    ({"kind": "sigmoid", "f_max": 20, "u50": 50, "slope": 0.5, "t_min": 80}, "irc.t_min"),
    ({"kind": "sigmoid", "f_max": 20, "u50": 50, "slope": 0.1}, "irc.t_min"),
    ({"kind": "sigmoid", "f_max": True, "u50": 50, "slope": 0.1, "t_min": 1}, "irc.f_max"),
])
def test_bad_irc_refused_naming_key(d: dict, key: str) -> None:
    with pytest.raises(ModelError, match="^" + key):
        irc_from_json(d)
