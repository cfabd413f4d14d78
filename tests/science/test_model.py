"""The Hammerstein model's JSON and its validation (DESIGN.md section 5)."""

from __future__ import annotations

import copy

import pytest

from fesdash.science.irc import PolynomialIrc
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel, ModelError
from tests.science._model_helpers import paper_json


def _paper_model_json() -> dict:
    d = paper_json()
    return {"irc": d["irc"], "lad": d["lad"], "tau": d["tau"]}


def test_paper_model_from_json() -> None:
    m = HammersteinModel.from_json(_paper_model_json())
    assert isinstance(m.irc, PolynomialIrc)
    assert m.lad == Lad(1.5, 2.0, 1.5)
    assert m.tau_s == 0.1
    assert m.to_json() == _paper_model_json()
    assert HammersteinModel.from_json(m.to_json()) == m


@pytest.mark.parametrize("tau, h, d", [(0.1, 0.01, 10), (0.104, 0.01, 10), (0.106, 0.01, 11),
                                       (0.0, 0.01, 0), (0.1, 0.001, 100), (0.037, 0.02, 2)])
def test_delay_samples_rounds(tau: float, h: float, d: int) -> None:
    m = HammersteinModel.from_json({**_paper_model_json(), "tau": tau})
    assert m.delay_samples(h) == d


def test_identification_report_keys_are_ignored_on_load() -> None:
    d = _paper_model_json()
    d["tau_paper_rule"] = 0.52
    d["irc"] = {**d["irc"], "order": 4, "t_min": 1.0, "t_max": 2.0, "f_max": 3.0,
                "fit_table": [{"order": 1, "r2": 0.9, "adj_r2": 0.9, "rmse": 1.0}]}
    d["lad"] = {**d["lad"], "fit_percent": 97.0}
    m = HammersteinModel.from_json(d)
    assert m.irc.f_max_n == pytest.approx(26.536, abs=1e-3)
    assert m == HammersteinModel.from_json(_paper_model_json())


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d.update(tau=-0.1), "tau"),
    (lambda d: d.update(tau=float("nan")), "tau"),
    (lambda d: d.update(tau="0.1"), "tau"),
    (lambda d: d.pop("tau"), "tau"),
    (lambda d: d.pop("lad"), "lad"),
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d["lad"].update(a1=-2.0), "lad.a1"),
    (lambda d: d["lad"].update(a3=1.0), "lad.a3"),
    (lambda d: d["irc"].update(coefficients=[1.0, float("inf")]), r"irc.coefficients\[1\]"),
    (lambda d: d.update(irc={"kind": "sigmoid", "f_max": 20, "u50": 40, "slope": 0.9, "t_min": 70}),
     "irc.t_min"),
])
def test_bad_model_refused_naming_key(mutate, key: str) -> None:
    d = copy.deepcopy(_paper_model_json())
    mutate(d)
    with pytest.raises(ModelError, match="^" + key):
        HammersteinModel.from_json(d)


def test_model_error_is_value_error() -> None:
    assert issubclass(ModelError, ValueError)
    with pytest.raises(ValueError, match="^model"):
        HammersteinModel.from_json([1, 2])
