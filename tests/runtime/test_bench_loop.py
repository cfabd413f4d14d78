"""``fesdash bench loop`` runs and reports its keys (a short run: figures are for docs/benchmarks.md, not
asserted here)."""

from __future__ import annotations

import argparse

from fesdash.tools import bench_loop


def test_bench_loop_reports_the_issue_keys():
    args = argparse.Namespace(rate=200.0, seconds=2.5, estop_every=0.8, no_load=False, json=True)
    result = bench_loop.run(args)
    assert set(result["lateness_ms"]) == {"p50", "p99", "max"}
    assert result["lateness_ms"]["p50"] <= result["lateness_ms"]["p99"] <= result["lateness_ms"]["max"]
    assert isinstance(result["overruns"], int) and result["ticks"] > 200
    assert result["estops"] >= 1 and set(result["estop_latency_ms"]) >= {"p50", "p99"}
    assert result["samples_received"] > 0 and result["load_iterations"] > 0
    assert "lateness p50" in bench_loop.format_text(result)
