from __future__ import annotations

import pytest

from fesdash.config import SettingsError, load_settings


def test_defaults_are_the_documented_ones(monkeypatch, tmp_path):
    monkeypatch.delenv("FESDASH_DATA_DIR")
    s = load_settings()
    assert s.host == "127.0.0.1"
    assert s.port == 8000
    assert s.control_period_s == 0.01
    assert s.stimulator == "virtual" and s.force_sensor == "virtual"
    assert s.virtual_participant == "paper"
    assert s.virtual_speed == 1.0
    assert str(s.data_dir) == "data"
    assert s.database_url == "sqlite:///data/fesdash.sqlite3"
    assert s.devices_are_virtual


def test_environment_names_are_read(monkeypatch, tmp_path):
    monkeypatch.setenv("FESDASH_PORT", "9123")
    monkeypatch.setenv("FESDASH_CONTROL_PERIOD_S", "0.001")
    monkeypatch.setenv("FESDASH_STIMULATOR", "sciencemode2:/dev/ttyUSB0")
    monkeypatch.setenv("FESDASH_FORCE_SENSOR", "line:socket://127.0.0.1:7000")
    monkeypatch.setenv("FESDASH_VIRTUAL_SPEED", "0")
    monkeypatch.setenv("FESDASH_DATABASE_URL", "postgresql+psycopg://u@h/db")
    s = load_settings()
    assert s.port == 9123 and s.control_period_s == 0.001 and s.virtual_speed == 0
    assert s.stimulator_spec == ("sciencemode2", "/dev/ttyUSB0")
    assert s.force_sensor_spec == ("line", "socket://127.0.0.1:7000")
    assert s.database_url == "postgresql+psycopg://u@h/db"
    assert not s.devices_are_virtual


def test_overrides_beat_environment(monkeypatch):
    monkeypatch.setenv("FESDASH_PORT", "9123")
    assert load_settings(port=9200).port == 9200
    assert load_settings(port=None).port == 9123


@pytest.mark.parametrize(
    ("env", "value", "needle"),
    [
        ("FESDASH_PORT", "0", "FESDASH_PORT"),
        ("FESDASH_PORT", "70000", "FESDASH_PORT"),
        ("FESDASH_CONTROL_PERIOD_S", "0.1", "FESDASH_CONTROL_PERIOD_S"),
        ("FESDASH_CONTROL_PERIOD_S", "0", "FESDASH_CONTROL_PERIOD_S"),
        ("FESDASH_CONTROL_PERIOD_S", "nan", "FESDASH_CONTROL_PERIOD_S"),
        ("FESDASH_VIRTUAL_SPEED", "-1", "FESDASH_VIRTUAL_SPEED"),
        ("FESDASH_VIRTUAL_SPEED", "inf", "FESDASH_VIRTUAL_SPEED"),
        ("FESDASH_STIMULATOR", "rehastim", "FESDASH_STIMULATOR"),
        ("FESDASH_STIMULATOR", "line:", "FESDASH_STIMULATOR"),
        ("FESDASH_FORCE_SENSOR", "sciencemode2:/dev/ttyUSB0", "FESDASH_FORCE_SENSOR"),
        ("FESDASH_VIRTUAL_PARTICIPANT", "/nonexistent/who.json", "FESDASH_VIRTUAL_PARTICIPANT"),
        ("FESDASH_HOST", " ", "FESDASH_HOST"),
    ],
)
def test_impossible_values_are_refused_naming_the_setting(monkeypatch, env, value, needle):
    monkeypatch.setenv(env, value)
    with pytest.raises(SettingsError) as info:
        load_settings()
    assert needle in str(info.value)
