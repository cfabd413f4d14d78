"""``fesdash bench api --flood``, reduced: a real server, 3 e-stops quiet and 3 under 20 log-ins and a
2 MB upload. Checks the report's shape and that every e-stop latched; never how fast (docs/benchmarks.md
has the figures)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from fesdash.tools import bench_api

pytestmark = pytest.mark.slow


def _fesdash() -> str:
    return shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"


def test_reduced_flood_reports_every_estop_latched() -> None:
    estops = 3
    out = subprocess.run([_fesdash(), "bench", "api", "--flood", "--estops", str(estops), "--logins", "20",
                          "--upload-mb", "2", "--json"], capture_output=True, text=True, timeout=280)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    assert result["benchmark"] == "api --flood"
    assert "upper bound" in result["method"]
    for phase in ("quiet", "loaded"):
        lat = result["estop_latency_ms"][phase]
        assert set(lat) >= {"p50", "p99", "max", "n"}
        assert lat["n"] == lat["requested"] == estops
        assert 0 < lat["p50"] <= lat["p99"] <= lat["max"]
        rows = result["estops"][phase]
        assert len(rows) == estops
        assert all(r["latched"] and r["answer_status"] == 200 for r in rows), rows
        # the figure is the smaller of two upper bounds, each kept
        for r in rows:
            assert r["latency_ms"] <= r["event_ms"] + 0.01  # each rounded to 1 us
            if r["control_latency_ms"] is not None:
                assert r["latency_ms"] <= r["answer_ms"] + r["control_latency_ms"] + 0.01
    assert all(r["logins_in_flight"] is not None for r in result["estops"]["loaded"])
    logins = result["load"]["logins"]
    assert logins["concurrency"] == 20
    assert sum(logins["answered"].values()) + sum(logins["errors"].values()) > 0
    assert all(isinstance(k, str) and isinstance(v, int) for k, v in logins["answered"].items())
    upload = result["load"]["upload"]
    assert upload["bytes"] == 2_000_000 and upload["path"] == bench_api.UPLOAD_PATH
    assert upload["status"] is not None or upload["error"] is not None
    assert set(result["met"]) == set(bench_api.FLOOD_GOALS)
    assert all(isinstance(v, bool) for v in result["met"].values())
    assert result["machine"]["nproc"] >= 1
    text = bench_api.format_text(result)
    assert "| loaded | 3 / 3 |" in text and "| quiet | 3 / 3 |" in text


@pytest.mark.parametrize("option, value", [("--estops", "0"), ("--logins", "-1"), ("--upload-mb", "nan")])
def test_flood_refuses_a_bad_option_by_name(option: str, value: str) -> None:
    out = subprocess.run([_fesdash(), "bench", "api", "--flood", option, value], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and option in out.stderr, out.stderr
