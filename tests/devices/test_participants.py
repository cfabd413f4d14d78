"""Presets and participant files."""

from __future__ import annotations

import json

import pytest

from fesdash.devices.participants import load_participant, load_participant_json, preset_json, preset_names
from fesdash.science.irc import ModelError, SigmoidIrc
from tests.conftest import REPO_ROOT, SHARED_DIR

PRESETS_DIR = REPO_ROOT / "backend" / "fesdash" / "devices" / "presets"
SHARED_PAPER = SHARED_DIR / "participants" / "paper.json"


def test_preset_names() -> None:
    names = preset_names()
    assert names[0] == "paper"
    assert set(names) == {"paper", "weaker", "stronger", "longer-delay", "fast", "slow", "sigmoid"}


def test_paper_preset_is_the_shared_file_exactly() -> None:
    assert (PRESETS_DIR / "paper.json").read_bytes() == SHARED_PAPER.read_bytes()
    shared = json.loads(SHARED_PAPER.read_text())
    assert preset_json("paper") == shared
    assert load_participant("paper").to_json() == shared


@pytest.mark.parametrize("name", ["paper", "weaker", "stronger", "longer-delay", "fast", "slow", "sigmoid"])
def test_every_preset_loads_and_round_trips(name: str) -> None:
    spec = load_participant(name)
    assert spec.to_json() == preset_json(name)
    # the input disturbance is the harsh reading of MATH.md section 4: 0.15 x tolerated maximum
    assert spec.input_noise_std == pytest.approx(0.15 * spec.tolerated_max)
    assert spec.model.lad.dc_gain == pytest.approx(1.0)


def test_presets_differ_as_described() -> None:
    paper = load_participant("paper").model
    weaker, stronger = load_participant("weaker").model, load_participant("stronger").model
    assert weaker.irc.f_max_n == pytest.approx(0.6 * paper.irc.f_max_n, rel=1e-3)
    assert stronger.irc.f_max_n == pytest.approx(1.5 * paper.irc.f_max_n, rel=1e-3)
    assert load_participant("longer-delay").model.tau_s == 0.2
    fast, slow = load_participant("fast").model.lad, load_participant("slow").model.lad
    assert fast.poles[0].real == pytest.approx(2 * paper.lad.poles[0].real)
    assert slow.poles[0].real == pytest.approx(0.6 * paper.lad.poles[0].real)
    assert isinstance(load_participant("sigmoid").model.irc, SigmoidIrc)


def test_load_from_path_and_dict(tmp_path) -> None:
    d = preset_json("fast")
    path = tmp_path / "p.json"
    path.write_text(json.dumps(d))
    assert load_participant(str(path)) == load_participant("fast")
    assert load_participant(path) == load_participant("fast")
    assert load_participant(d) == load_participant("fast")
    assert load_participant_json(d) is d


def test_bad_names_and_files(tmp_path) -> None:
    with pytest.raises(ValueError, match="neither a preset"):
        load_participant("nobody")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_participant(str(bad))
    d = preset_json("paper")
    d["lad"]["a1"] = -1
    with pytest.raises(ModelError, match="^lad.a1"):
        load_participant(d)
