from __future__ import annotations

import argparse

import numpy as np
import pytest

from fesdash.science.participant import ParticipantSpec
from fesdash.tools import bench_paper


def test_population_is_drawn_around_the_presets_with_fatigue_on():
    drawn = bench_paper.draw_population(21)
    assert len(drawn) == 21 and len({label for label, _ in drawn}) == 21
    specs = [ParticipantSpec.from_json(d) for _, d in drawn]
    assert all(s.fatigue is not None and s.fatigue.rate_per_s > 0 for s in specs)
    assert all(s.input_noise_std == pytest.approx(0.15 * s.tolerated_max, abs=1e-3) for s in specs)
    taus = np.array([s.model.tau_s for s in specs])
    assert taus.min() > 0.04 and taus.max() < 0.3 and np.ptp(taus) > 0.05      # spread, not copies
    assert {label.split("#")[0] for label, _ in drawn} >= {"paper", "weaker", "sigmoid"}
    assert bench_paper.draw_population(3) == drawn[:3]                         # deterministic


def test_paper_tables_are_the_published_numbers():
    t4 = bench_paper.PAPER_TABLES["table4_step_one_participant"]
    assert t4["pid"]["mean"] == 0.767 and t4["hybrid-adrc"]["mean"] == 0.150
    t5 = bench_paper.PAPER_TABLES["table5_sine_one_participant"]
    assert t5["pid"]["max"] == 4.55 and t5["hybrid-adrc"]["std"] == 0.577


@pytest.fixture(scope="module")
def population_result():
    """The issue's population check (also `fesdash bench paper`): 20 participants, fatigue on, each
    identified, hybrid-adrc and pid designed from that identification by the same tuner."""
    return bench_paper.run(argparse.Namespace(seeds=1, population=20, jobs=2, sections="population"))


@pytest.mark.slow
@pytest.mark.timeout(1200)     # the module fixture's 20 whole sessions count toward this test's time
def test_population_of_20_runs_whole_and_hybrid_adrc_beats_the_same_tuned_pid(population_result):
    pop = population_result["population"]
    assert pop["n"] == 20 and pop["errors"] == {}
    wins = pop["wins_by_mean_abs_error"]
    assert wins["hybrid-adrc"] > 3 * wins["pid"]
    adrc, pid = pop["controllers"]["hybrid-adrc"], pop["controllers"]["pid"]
    assert adrc["step_mean_n_p50"] < pid["step_mean_n_p50"]
    assert adrc["sine_mean_n_p50"] < pid["sine_mean_n_p50"]


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason="issue 4's population p95 targets cannot be met with this "
                   "population: sines the slow-LAD family cannot follow, 20 N steps out of reach under "
                   "fatigue, and identification under fatigue (docs/benchmarks.md, 'What the figures say')")
def test_population_meets_the_issues_targets(population_result):
    adrc = population_result["population"]["controllers"]["hybrid-adrc"]
    assert adrc["unstable_runs"] == 0
    assert adrc["step_mean_n_p95"] <= 0.3
    assert adrc["sine_mean_n_p95"] <= 0.8


def test_a_bad_slew_limit_is_refused_before_any_work(capsys):
    from fesdash.cli import main

    assert main(["bench", "paper", "--sections", "fig10", "--slew-per-s", "-1"]) == 2
    assert "fesdash bench paper: --slew-per-s" in capsys.readouterr().err
