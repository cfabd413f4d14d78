"""``fesdash bench loop --load``: its options and how it counts and reports faults (the run itself takes
half an hour of real time and a browser; its figures are in docs/benchmarks.md, not asserted here)."""

from __future__ import annotations

import argparse

import pytest

from fesdash.tools import bench_loop


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    p.add_argument("--json", action="store_true")
    bench_loop.add_arguments(p)
    return p.parse_args(list(argv))


def test_the_options_default_to_the_issues_run():
    args = parse("--load")
    assert args.load and args.sessions == 20 and args.tracking_s == 16.0 and args.busy == 1
    assert args.compare is None and not args.no_browser
    assert parse("--load", "--compare", "ad414c6").compare == "ad414c6"


def test_a_bad_option_is_refused_with_its_name():
    with pytest.raises(ValueError, match="--sessions"):
        bench_loop.run_load(parse("--load", "--sessions", "0"))


def row(device: str, fault: str | None, lateness: float, gap: float | None = None,
        neighbours: int = 0) -> dict:
    proc = {"status": "aborted" if fault else "completed", "lateness_max_ms": lateness}
    out = {"device": device, "fault": fault, "session_id": 1, "max_voltage_test": proc,
           "emulated_sensor_late_writes": int(gap is not None), "emulated_sensor_longest_gap_ms": gap,
           "realtime_neighbours": neighbours}
    if not fault:
        out["tracking"] = {"status": "completed", "lateness_max_ms": lateness}
    return out


def test_faults_are_counted_per_device_with_what_else_happened_meanwhile():
    rows = [row("virtual", None, 0.3), row("serial", "No force reading for 40 ms", 0.5, gap=12.0),
            row("virtual", "The control loop ran 35.5 ms late", 35.5, neighbours=1), row("serial", None, 0.2)]
    s = bench_loop._summary(rows)
    assert (s["faults"], s["faults_virtual"], s["faults_serial"]) == (2, 1, 1)
    assert s["tracking_completed"] == 2
    assert s["sessions_with_realtime_neighbours"] == 1 and s["sessions_with_emulated_sensor_late"] == 1
    assert "longest gap 12.0 ms" in s["fault_reasons"][0] and "neighbours 1" in s["fault_reasons"][1]
    result = {"sessions": 4, "tracking_s": 16.0, "seconds": 1.0, "load_average_after": [1, 1, 1],
              "machine": {"nproc": 2, "cpu": "x", "kernel": "k", "load_average": [1, 1, 1]},
              "load": {}, "arms": {"this tree": {**s, "emulators": ""}}}
    text = bench_loop.format_text(result)
    assert "2 faults in 4 sessions (1 virtual, 1 serial)" in text and "fault: serial" in text
