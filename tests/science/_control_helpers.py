"""Helpers for engineer B's control tests: simple plants of our own and the paper participant."""

from __future__ import annotations

import json

from fesdash.science.irc import PolynomialIrc
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel
from fesdash.science.participant import ParticipantSpec
from tests.conftest import SHARED_DIR


def paper_spec(**changes) -> ParticipantSpec:
    spec = ParticipantSpec.from_json(json.loads((SHARED_DIR / "participants" / "paper.json").read_text()))
    return spec.replace(**changes) if changes else spec


def linear_model(tau_s: float = 0.0, b0: float = 1.5, a1: float = 2.0, a0: float = 1.5) -> HammersteinModel:
    """``f(u) = u`` on [0, 100] (no dead zone), the paper's LAD, an optional delay."""
    return HammersteinModel(PolynomialIrc((0.0, 1.0), u_max=100.0), Lad(b0, a1, a0), tau_s)


def linear_spec(tau_s: float = 0.0, **kw) -> ParticipantSpec:
    return ParticipantSpec(linear_model(tau_s), tolerated_max=100.0, **kw)
