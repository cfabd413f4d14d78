from __future__ import annotations

import argparse

from fesdash.science.controllers import CONTROLLER_NAMES
from fesdash.tools import bench_sim


def test_bench_sim_reports_a_realtime_factor_per_controller():
    result = bench_sim.run(argparse.Namespace(repeats=1, no_tuning=True))
    assert set(result["controllers"]) == set(CONTROLLER_NAMES)
    assert result["trial"]["ticks"] == 1600 and result["trial"]["duration_s"] == 16.0
    for c in result["controllers"].values():
        # the factor is simulated time over CPU time: consistent with the CPU time it reports
        assert c["realtime_factor"] > 0
        expected = 16.0 / (c["cpu_ms_median"] / 1e3)
        assert abs(c["realtime_factor"] - expected) <= 0.01 * expected + 1
    assert result["realtime_factor"] == result["controllers"]["hybrid-adrc"]["realtime_factor"]
    assert "realtime_factor" in bench_sim.format_text(result)
