"""The plant: the delay in whole samples, step vs vectorised simulation, substeps, against scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from fesdash.science.irc import PolynomialIrc
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel
from fesdash.science.plant import Plant, simulate
from tests.science._model_helpers import paper_coefficients


def _model(tau: float, lad: Lad | None = None) -> HammersteinModel:
    return HammersteinModel(PolynomialIrc(paper_coefficients()), lad or Lad(1.5, 2.0, 1.5), tau)


def _u(n: int, h: float) -> np.ndarray:
    t = np.arange(n) * h
    return np.clip(45 + 40 * np.sin(2 * np.pi * t / 3.0) + 5 * np.sin(2 * np.pi * t * 1.7), 0, 100)


@pytest.mark.parametrize("tau, h", [(0.1, 0.01), (0.0, 0.01), (0.047, 0.01), (0.1, 0.003), (0.25, 0.02)])
def test_delay_shifts_by_exactly_round_tau_over_h(tau: float, h: float) -> None:
    u = _u(800, h)
    y0 = simulate(_model(0.0), u, h)
    y = simulate(_model(tau), u, h)
    d = int(round(tau / h))
    assert _model(tau).delay_samples(h) == d
    np.testing.assert_array_equal(y[:d], 0.0)
    np.testing.assert_allclose(y[d:], y0[:len(u) - d], rtol=0, atol=1e-12)
    # and the same through the step-by-step plant
    p = Plant(_model(tau), h)
    ys = np.array([p.step(float(x)) for x in u])
    np.testing.assert_allclose(ys, y, rtol=0, atol=1e-10)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_plant_against_scipy_reference_pipeline() -> None:
    """IRC by numpy polyval, delay by index shift, LAD by cont2discrete + dlsim: all independent of ours."""
    h, tau = 0.01, 0.1
    u = _u(1500, h)
    c = np.array(paper_coefficients())
    poly = np.polynomial.Polynomial(c)
    crit = poly.deriv().roots().real
    t_max = float(np.max(crit))
    t_min = float(min(r.real for r in poly.roots() if abs(r.imag) < 1e-9 and r.real > 0))
    w = np.where(u < t_min, 0.0, np.where(u >= t_max, poly(t_max), poly(u)))
    d = 10
    w_d = np.concatenate([np.zeros(d), w[:-d]])
    sys_d = signal.cont2discrete(([1.5], [1.0, 2.0, 1.5]), h, method="zoh")
    _, y_ref = signal.dlsim(sys_d, np.append(w_d, 0.0))  # tf route: fine at 10 ms
    p = Plant(_model(tau), h)
    ys = np.array([p.step(float(x)) for x in u])
    np.testing.assert_allclose(ys, y_ref[1:, 0], rtol=0, atol=1e-9)


def test_substeps_equal_a_finer_plant_with_held_input() -> None:
    h, m, tau = 0.01, 10, 0.1037
    u = _u(400, h)
    coarse = Plant(_model(tau), h, substeps=m)
    fine = Plant(_model(tau), h / m)
    assert coarse.delay_subsamples == int(round(tau / (h / m))) == 104
    for x in u:
        yc = coarse.step(float(x))
        for _ in range(m):
            yf = fine.step(float(x))
        assert yc == pytest.approx(yf, abs=1e-10)


def test_reset_and_rest() -> None:
    p = Plant(_model(0.1), 0.01)
    for _ in range(300):
        p.step(60.0)
    assert p.force_n > 5
    p.reset()
    assert p.force_n == 0.0
    assert all(p.step(0.0) == 0.0 for _ in range(50))
    with pytest.raises(ValueError, match="substeps"):
        Plant(_model(0.1), 0.01, substeps=0)


def test_static_gain_is_irc() -> None:
    p = Plant(_model(0.1), 0.01)
    for _ in range(3000):
        y = p.step(60.0)
    assert y == pytest.approx(_model(0.1).irc.force_scalar(60.0), rel=1e-6)
