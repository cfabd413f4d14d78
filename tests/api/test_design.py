"""``/api/simulate`` and ``/api/tune`` on a model given as JSON (in the worker pool)."""

from __future__ import annotations

import json

import pytest

from tests.conftest import SHARED_DIR


@pytest.fixture()
def paper_model():
    d = json.loads((SHARED_DIR / "participants" / "paper.json").read_text())
    return {k: d[k] for k in ("irc", "lad", "tau")}


def test_tune_the_papers_preset_and_errors(api, clinician, paper_model):
    from fesdash.science.controllers import PRESETS

    r = clinician.post("/api/tune", json={"model": paper_model, "controller": "hybrid-adrc-paper"})
    assert r.status_code == 200, r.text
    assert r.json()["controller"] == "hybrid-adrc-paper"
    preset = PRESETS["hybrid-adrc-paper"]
    assert {k: r.json()["parameters"][k] for k in preset} == preset
    r = clinician.post("/api/tune", json={"model": paper_model, "controller": "bang-bang"})
    assert r.status_code == 422 and "controller" in r.json()["detail"]
    r = clinician.post("/api/tune", json={"model": {**paper_model, "tau": -1}, "controller": "pid"})
    assert r.status_code == 422 and "tau" in r.json()["detail"]
    r = clinician.post("/api/tune", json={"controller": "pid"})
    assert r.status_code == 422 and "exactly one" in r.text
    assert clinician.post("/api/tune", json={"session_id": 99, "controller": "pid"}).status_code == 404


def test_simulate_returns_arrays_and_metrics_that_agree(api, clinician, paper_model):
    import numpy as np

    body = {"model": paper_model, "controller": {"name": "hybrid-adrc-paper", "parameters": {}},
            "reference": {"kind": "step", "amplitude": 10}, "duration_s": 4}
    r = clinician.post("/api/simulate", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert len(out["t_s"]) == len(out["force_n"]) == 401 and out["period_s"] == 0.01  # t = 0 .. 4 s
    # The reported RMSE is the RMSE of the returned arrays on the reported window (an independent recompute).
    t, ref, f = (np.array(out[k]) for k in ("t_s", "reference_n", "force_n"))
    start, end = out["metrics"]["window_s"]
    w = (t >= start - 1e-9) & (t <= end + 1e-9)
    assert out["metrics"]["rmse"] == pytest.approx(np.sqrt(np.mean((ref[w] - f[w]) ** 2)), rel=0.05)
    assert max(out["stimulation"]) <= 100.0
    bad = clinician.post("/api/simulate", json={**body, "reference": {"kind": "zigzag"}})
    assert bad.status_code == 422 and bad.json()["detail"].startswith("reference")
    bad = clinician.post("/api/simulate", json={**body, "controller": {"name": "pid",
                                                                       "parameters": {"kq": 1}}})
    assert bad.status_code == 422 and "kq" in bad.json()["detail"]
