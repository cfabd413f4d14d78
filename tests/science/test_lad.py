"""The LAD's exact ZOH discretisation against scipy.signal (issue 3, "Done when")."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from fesdash.science.lad import Lad
from fesdash.science.model import ModelError
from fesdash.science.plant import filter_activation

PAPER_LAD = Lad(1.5, 2.0, 1.5)


def _inputs(n: int, h: float) -> dict[str, np.ndarray]:
    t = np.arange(n) * h
    return {
        "step": np.ones(n),
        "steps": np.where(t < 2, 5.0, np.where(t < 5, 12.0, 0.0)),
        "sine": 10 * np.sin(2 * np.pi * t / 8.0) + 10,
        "fast_sine": np.sin(2 * np.pi * 3.0 * t),
    }


@pytest.mark.parametrize("lad", [PAPER_LAD, Lad(4.0, 5.0, 4.0), Lad(1.0, 2.0, 1.0), Lad(9.0, 1.2, 9.0)])
@pytest.mark.parametrize("h", [0.01, 0.001, 0.037])
def test_discretisation_matches_scipy_cont2discrete_dlsim(lad: Lad, h: float) -> None:
    n = int(round(10.0 / h))
    # scipy's own state-space route (its transfer-function route is ill-conditioned at small h: scipy warns)
    a = np.array([[0.0, 1.0], [-lad.a0, -lad.a1]])
    sys_d = signal.cont2discrete((a, np.array([[0.0], [lad.b0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))),
                                 h, method="zoh")
    for name, w in _inputs(n, h).items():
        _, y_ref, _ = signal.dlsim(sys_d, w)    # y_ref[k] = F(k h)
        y = filter_activation(lad, w, h)         # y[k] = F((k + 1) h)
        np.testing.assert_allclose(y[:-1], y_ref[1:, 0], rtol=0, atol=1e-9, err_msg=name)
        dl = lad.discretize(h)                   # and stepping the state by hand
        x = np.zeros(2)
        ad, bd = np.array(dl.ad), np.array(dl.bd)
        out = []
        for wk in w[:200]:
            x = ad @ x + bd * wk
            out.append(x[0])
        np.testing.assert_allclose(out, y[:200], rtol=0, atol=1e-9, err_msg=name)


def test_discretisation_matches_continuous_lsim_with_held_input() -> None:
    h = 0.01
    t = np.arange(1000) * h
    w = 10 * np.sin(2 * np.pi * t / 8.0) + 10
    _, y_ref, _ = signal.lsim(([1.5], [1.0, 2.0, 1.5]), w, t, interp=False)
    y = filter_activation(PAPER_LAD, w, h)
    np.testing.assert_allclose(y[:-1], y_ref[1:], rtol=0, atol=1e-9)


def test_step_response_closed_form_against_scipy_step() -> None:
    t = np.linspace(0, 10, 501)
    for lad in (PAPER_LAD, Lad(1.0, 2.0, 1.0), Lad(2.0, 3.0, 2.0)):
        _, y_ref = signal.step(([lad.b0], [1.0, lad.a1, lad.a0]), T=t)
        np.testing.assert_allclose(lad.step_response(t), y_ref, atol=1e-9)


def test_poles_gain_and_scaling() -> None:
    p1, p2 = PAPER_LAD.poles
    assert sorted([p1.imag, p2.imag]) == pytest.approx([-np.sqrt(0.5), np.sqrt(0.5)])
    assert p1.real == pytest.approx(-1.0) and p2.real == pytest.approx(-1.0)
    assert PAPER_LAD.dc_gain == 1.0
    fast = PAPER_LAD.with_poles_scaled(2.0)
    assert sorted(np.array(fast.poles), key=np.imag) == pytest.approx(
        sorted(2 * np.array(PAPER_LAD.poles), key=np.imag))
    assert fast.dc_gain == pytest.approx(1.0)
    assert fast.damping_ratio == pytest.approx(PAPER_LAD.damping_ratio)


def test_json_round_trip_and_report_key() -> None:
    assert Lad.from_json(PAPER_LAD.to_json()) == PAPER_LAD
    assert Lad.from_json({"b0": 1.5, "a1": 2, "a0": 1.5, "fit_percent": 97.0}) == PAPER_LAD


@pytest.mark.parametrize("d, key", [
    ({"b0": 1.5, "a1": -2.0, "a0": 1.5}, "lad.a1"),
    ({"b0": 1.5, "a1": 2.0, "a0": 0.0}, "lad.a0"),
    ({"b0": 1.5, "a1": 2.0, "a0": -1.0}, "lad.a0"),
    ({"b0": -1.5, "a1": 2.0, "a0": 1.5}, "lad.b0"),
    ({"b0": 1.5, "a1": 2.0}, "lad.a0"),
    ({"b0": 1.5, "a1": 2.0, "a0": 1.5, "a2": 1.0}, "lad.a2"),
    ({"b0": 1.5, "a1": float("inf"), "a0": 1.5}, "lad.a1"),
    ({"b0": "1.5", "a1": 2.0, "a0": 1.5}, "lad.b0"),
    ([1.5, 2.0, 1.5], "lad"),
])
def test_bad_lad_refused_naming_key(d, key: str) -> None:
    with pytest.raises(ModelError, match="^" + key):
        Lad.from_json(d)


@pytest.mark.parametrize("lad", [PAPER_LAD, Lad(1.0, 2.0, 1.0), Lad(1.0, 2.0 + 1e-9, 1.0),
                                 Lad(4.0, 10.0, 4.0), Lad(100.0, 0.5, 100.0)])
@pytest.mark.parametrize("h", [0.01, 0.001, 0.1])
def test_closed_form_discretisation_equals_matrix_exponential(lad: Lad, h: float) -> None:
    a, b = lad.discretize(h), lad.discretize_expm(h)
    np.testing.assert_allclose(np.array(a.ad), np.array(b.ad), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(a.bd), np.array(b.bd), rtol=1e-12, atol=1e-16)
