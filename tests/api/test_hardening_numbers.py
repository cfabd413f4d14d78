"""Numbers in request bodies are strict and finite, free-form collections are bounded, and a 422 names the
field without echoing what was sent (docs/safety.md, "Accounts and input")."""

from __future__ import annotations

import pytest

from fesdash.config import SettingsError, load_settings


def test_max_body_bytes_setting_defaults_to_one_mebibyte_and_refuses_nonsense(monkeypatch):
    assert load_settings().max_body_bytes == 1048576
    monkeypatch.setenv("FESDASH_MAX_BODY_BYTES", "2048")
    assert load_settings().max_body_bytes == 2048
    for bad in ("0", "-1", "lots", "1.5"):
        monkeypatch.setenv("FESDASH_MAX_BODY_BYTES", bad)
        with pytest.raises(SettingsError, match="FESDASH_MAX_BODY_BYTES"):
            load_settings()
