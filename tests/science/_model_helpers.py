"""Helpers for engineer A's model tests: the paper participant, read straight from the shared file."""

from __future__ import annotations

import json

from tests.conftest import SHARED_DIR

PAPER_FILE = SHARED_DIR / "participants" / "paper.json"


def paper_json() -> dict:
    return json.loads(PAPER_FILE.read_text())


def paper_coefficients() -> tuple[float, ...]:
    return tuple(paper_json()["irc"]["coefficients"])
