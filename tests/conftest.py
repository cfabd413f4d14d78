"""Shared fixtures. Tests mirror the package: tests/science, tests/devices, tests/runtime, ..."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / "shared"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(autouse=True)
def _clean_fesdash_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Every test starts from the defaults, with its own data directory."""
    import os

    for name in list(os.environ):
        if name.startswith("FESDASH_"):
            monkeypatch.delenv(name)
    monkeypatch.setenv("FESDASH_DATA_DIR", str(tmp_path / "data"))
