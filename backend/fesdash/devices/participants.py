"""Virtual-participant presets and participant files (DESIGN.md section 5).

The presets are JSON files in ``devices/presets/`` (package data). ``paper`` is participant 3 of the seed
paper exactly as ``shared/participants/paper.json`` gives it; the others are the project's, and differ from
it the way people differ from each other:

- ``weaker`` / ``stronger``: the paper's recruitment curve scaled by 0.6 / 1.5 (f_max 15.9 N / 39.8 N), with
  a lower / higher tolerated maximum (80 / 95) and the input disturbance at 0.15 x that maximum;
- ``longer-delay``: the paper participant with an electromechanical delay of 0.2 s instead of 0.1 s;
- ``fast`` / ``slow``: LAD poles x2 (-2 +- 1.41j) with tau 60 ms / x0.6 (-0.6 +- 0.42j) with tau 120 ms,
  unit DC gain kept;
- ``sigmoid``: logistic recruitment (f_max 30 N, u50 50, slope 0.12, t_min 15) and a better damped LAD
  (b0 = a0 = 2, a1 = 2.6), tau 80 ms, a curve no polynomial of the paper's family fits exactly.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from fesdash.science.participant import ParticipantSpec


def _presets_dir():
    return resources.files("fesdash.devices").joinpath("presets")


def preset_names() -> list[str]:
    """The preset names, sorted, ``paper`` first."""
    names = sorted(p.name[:-5] for p in _presets_dir().iterdir() if p.name.endswith(".json"))
    return sorted(names, key=lambda n: (n != "paper", n))


def preset_json(name: str) -> dict:
    """The preset's file as parsed JSON."""
    if name not in preset_names():
        raise ValueError(f"participant: no preset named {name!r} (presets: {', '.join(preset_names())})")
    return json.loads(_presets_dir().joinpath(f"{name}.json").read_text(encoding="utf-8"))


def load_participant_json(name_or_path: str | Path | dict) -> dict:
    """The parsed JSON of a preset name, a JSON file path, or an already-parsed dict (returned as is)."""
    if isinstance(name_or_path, dict):
        return name_or_path
    text = str(name_or_path)
    if isinstance(name_or_path, str) and text in preset_names():
        return preset_json(text)
    path = Path(text).expanduser()
    if not path.is_file():
        raise ValueError(f"participant: {text!r} is neither a preset ({', '.join(preset_names())}) "
                         "nor a JSON file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"participant: {path} is not valid JSON ({exc.msg}, line {exc.lineno})") from None


def load_participant(name_or_path: str | Path | dict) -> ParticipantSpec:
    """A ``ParticipantSpec`` from a preset name, a JSON file path, or a parsed dict.

    Errors are ``ValueError``s (``ModelError`` for a bad file) whose message names the bad key.
    """
    return ParticipantSpec.from_json(load_participant_json(name_or_path))
