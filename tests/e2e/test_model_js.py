"""The dashboard draws the identified model with its own small JavaScript (frontend/js/model.js): the
recruitment curve, its limits and the model's force for the measured stimulation. Checked in the browser
against the station's numerics (science/irc.py, science/plant.py: exact zero-order hold), which are
themselves checked against scipy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fesdash.science.irc import PolynomialIrc, SigmoidIrc
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel
from fesdash.science.plant import simulate
from tests.conftest import SHARED_DIR

pytestmark = pytest.mark.e2e

PAPER = json.loads(Path(SHARED_DIR / "participants" / "paper.json").read_text())
IMPORT = "async (args) => { const m = await import('/js/model.js'); return m[args.fn](...args.args); }"


def js(page, fn: str, *args):
    return page.evaluate(IMPORT, {"fn": fn, "args": list(args)})


def test_irc_limits_and_force_match_the_station(page, server):
    page.goto("/#/login")
    irc_json = {"kind": "polynomial", "coefficients": PAPER["irc"]["coefficients"]}
    irc = PolynomialIrc(tuple(irc_json["coefficients"]))
    limits = js(page, "ircLimits", irc_json)
    assert limits["t_min"] == pytest.approx(irc.t_min, abs=1e-6)
    assert limits["t_max"] == pytest.approx(irc.t_max, abs=1e-6)
    assert limits["f_max"] == pytest.approx(irc.f_max_n, abs=1e-9)
    for u in (0.0, 5.0, irc.t_min - 0.1, irc.t_min + 0.1, 30.0, 55.5, 80.0, irc.t_max, 99.0, 150.0):
        assert js(page, "ircForce", irc_json, u) == pytest.approx(irc.force_scalar(u), abs=1e-9), u

    sig_json = {"kind": "sigmoid", "f_max": 30.0, "u50": 50.0, "slope": 0.12, "t_min": 20.0}
    sig = SigmoidIrc(30.0, 50.0, 0.12, 20.0)
    assert js(page, "ircLimits", sig_json)["t_max"] == pytest.approx(sig.t_max, abs=1e-6)
    for u in (0.0, 19.9, 20.0, 35.0, 50.0, 80.0, 120.0):
        assert js(page, "ircForce", sig_json, u) == pytest.approx(sig.force_scalar(u), abs=1e-9), u


def test_model_force_matches_the_exact_zoh_simulation(page, server):
    page.goto("/#/login")
    model_json = {"irc": {"kind": "polynomial", "coefficients": PAPER["irc"]["coefficients"]},
                  "lad": PAPER["lad"], "tau": PAPER["tau"]}
    model = HammersteinModel(PolynomialIrc(tuple(PAPER["irc"]["coefficients"])), Lad(**PAPER["lad"]),
                             PAPER["tau"])
    period_s = 0.01
    # A staircase with rests, as the identification uses.
    u = np.concatenate([np.full(200, level) for level in (0, 40, 60, 0, 80, 90, 30, 0)])
    expected = simulate(model, u, period_s)
    got = np.array(js(page, "modelForce", model_json, u.tolist(), period_s))
    assert got.shape == expected.shape
    # RK4 with 10 substeps against the exact discretisation: the same curve to a small fraction of 1 N.
    assert np.max(np.abs(got - expected)) < 1e-4
    assert js(page, "modelFmax", model_json) == pytest.approx(model.f_max_n, abs=1e-9)
