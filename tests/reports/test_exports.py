from __future__ import annotations

import csv
import io
import json

import numpy as np

from fesdash.reports.exports import samples_csv, samples_json
from fesdash.reports.trial_report import report_html
from fesdash.store.codec import COLUMNS


def _samples(n: int = 5) -> dict[str, np.ndarray]:
    out = {name: np.linspace(0.1, 1.0, n) * (i + 1) for i, name in enumerate(COLUMNS)}
    out["seq"] = np.arange(100, 100 + n)
    out["flags"] = np.array([0, 1, 2, 4, 8][:n])
    out["z1"] = np.full(n, np.nan)
    out["force_n"][1] = 1 / 3  # needs every digit to round-trip
    return out


META = {"participant_code": "P-7", "trial_id": 3, "session_id": 2, "kind": "tracking", "status": "completed",
        "reason": None, "started_at": "2026-12-13T08:00:00+00:00", "ended_at": None,
        "parameters": {"controller": "pid", "reference": {"kind": "step",
                                                          "amplitude": 10}}, "model": {"tau": 0.1},
        "metrics": {"max": 1.0, "mean": 0.5, "mode": 0.4, "std": 0.2, "rmse": 0.6, "overshoot": None,
                    "rise_time_s": None, "settling_time_s": None, "window_s": [2.0, 7.0]},
        "notes": "<b>x</b>", "pain_rating": None, "sample_count": 5}


def test_csv_header_block_and_exact_values():
    text = samples_csv(META, _samples())
    lines = text.splitlines()
    comments = [x for x in lines if x.startswith("#")]
    assert "# participant_code: P-7" in comments
    params = next(x for x in comments if x.startswith("# parameters: "))
    assert json.loads(params.removeprefix("# parameters: "))["controller"] == "pid"
    model = next(x for x in comments if x.startswith("# model: ")).removeprefix("# model: ")
    assert json.loads(model) == {"tau": 0.1}
    units = json.loads(next(x for x in comments if x.startswith("# units: ")).removeprefix("# units: "))
    assert units["force_n"] == "N" and "after the safety gate" in units["stimulation"]
    rows = list(csv.DictReader(io.StringIO("\n".join(x for x in lines if not x.startswith("#")))))
    assert list(rows[0]) == list(COLUMNS) and len(rows) == 5
    assert float(rows[1]["force_n"]) == 1 / 3  # float64 round-trips exactly
    assert rows[0]["z1"] == "" and [int(r["flags"]) for r in rows] == [0, 1, 2, 4, 8]
    assert [int(r["seq"]) for r in rows] == [100, 101, 102, 103, 104]


def test_json_export_nan_is_null_and_columns_match():
    out = samples_json(META, _samples())
    json.dumps(out, allow_nan=False)  # valid JSON for browsers
    assert out["columns"] == list(COLUMNS) and out["samples"]["z1"] == [None] * 5
    assert out["samples"]["seq"] == [100, 101, 102, 103, 104] and out["meta"]["participant_code"] == "P-7"


def test_empty_trial_exports_a_header_only():
    empty = {name: np.empty(0) for name in COLUMNS}
    lines = [x for x in samples_csv(META, empty).splitlines() if not x.startswith("#")]
    assert lines == [",".join(COLUMNS)]


def test_report_is_self_contained_and_escapes_text():
    html = report_html(META, _samples(), [{"t_s": 0.5, "kind": "clamp", "reason": "ceiling <90>"}])
    assert "<script src=" not in html and "Plotly.newPlot" in html  # plotly.js inlined: works offline
    assert "RMSE" in html and "0.6" in html and "2 to 7" in html
    assert "&lt;b&gt;x&lt;/b&gt;" in html and "ceiling &lt;90&gt;" in html
    assert "P-7" in html


def test_report_lists_the_smoothness_of_the_stimulation_when_the_trial_has_it():
    meta = {**META, "metrics": {**META["metrics"], "stimulation_std_percent": 13.6,
                                "stimulation_activity_percent": 4.25, "stimulation_at_zero_fraction": 0.09,
                                "stimulation_at_ceiling_fraction": 0.43}}
    html = report_html(meta, _samples(), [])
    for label, value in (("stimulation std", "13.6"), ("stimulation activity", "4.25"),
                         ("stimulation at 0", "0.09"), ("stimulation at &gt;= 99 % of the ceiling", "0.43")):
        row = html.split(f"<th scope='row'>{label}", 1)[1].split("</tr>", 1)[0]
        assert f"<td>{value}</td>" in row
    assert "stimulation std" not in report_html(META, _samples(), [])   # an older trial: no such rows
