"""How the control signal becomes RehaStim2 pulses (no serial port needed)."""

from __future__ import annotations

import pytest

from fesdash.devices.sciencemode2.commands import ChannelPulse
from fesdash.devices.sciencemode2.settings import StimulationSettings


def test_pulse_width_control_at_a_fixed_current():
    s = StimulationSettings(current_ma=25)
    assert s.unit == "us" and s.intensity_range == (0.0, 500.0)
    assert s.pulse(123.4) == ChannelPulse(123, 25)
    assert s.pulse(123.6) == ChannelPulse(124, 25)
    assert s.pulse(900) == ChannelPulse(500, 25)  # clamped to the range
    assert s.pulse(0.4) == ChannelPulse(0, 0)      # zero is zero on both
    assert s.pulse(-5) == ChannelPulse(0, 0)


def test_current_control_at_a_fixed_pulse_width_and_the_current_density_limit():
    s = StimulationSettings(control="current", pulse_width_us=200, max_current_ma=100)
    assert s.unit == "mA" and s.intensity_range == (0.0, 100.0)
    assert s.pulse(42.2) == ChannelPulse(200, 42)
    # 2 mA/cm^2 of a 12.3 cm^2 electrode: 24.6 mA, the whole 24 mA
    limited = StimulationSettings(control="current", electrode_area_cm2=12.3)
    assert limited.intensity_range == (0.0, 24.0) and limited.pulse(30) == ChannelPulse(300, 24)
    with pytest.raises(ValueError, match="current_ma 30 exceeds the current-density limit.*= 24 mA"):
        StimulationSettings(current_ma=30, electrode_area_cm2=12.3)


@pytest.mark.parametrize(("frequency_hz", "interval_ms"), [(25, 40.0), (50, 20.0), (30, 33.5), (1, 1000.0),
                                                          (33.3, 30.0)])
def test_frequency_on_the_devices_half_millisecond_grid(frequency_hz, interval_ms):
    # t1 = coded * 0.5 ms + 1 ms: 30 Hz = 33.33 ms -> coded round(64.67) = 65 -> 33.5 ms;
    # 33.3 Hz = 30.03 ms -> coded round(58.06) = 58 -> 30.0 ms
    s = StimulationSettings(frequency_hz=frequency_hz)
    assert s.main_interval_ms == interval_ms
    assert s.channel_list().coded_main_interval == round((interval_ms - 1.0) / 0.5)
    assert s.period_s == pytest.approx(interval_ms / 1000)


@pytest.mark.parametrize(("field", "value", "words"), [
    ("control", "voltage", "control must be one of"),
    ("channel", 9, "channel must be 1..8"),
    ("frequency_hz", 60.0, "frequency_hz must be 1..50"),
    ("current_ma", 0, "current_ma must be 1.."),
    ("max_pulse_width_us", 600, "max_pulse_width_us must be 1..500"),
    ("pulse_mode", 3, "pulse_mode must be 0"),
    ("electrode_area_cm2", -1.0, "electrode_area_cm2 must be a positive area"),
])
def test_impossible_settings_are_refused_with_the_field(field, value, words):
    with pytest.raises(ValueError, match=words):
        StimulationSettings(**{field: value})


def test_from_options():
    s = StimulationSettings.from_options({"control": "current", "pulse_width_us": "250", "channel": "5",
                                          "frequency_hz": "20", "electrode_area_cm2": "25"})
    assert (s.control, s.pulse_width_us, s.channel, s.frequency_hz, s.electrode_area_cm2) == \
        ("current", 250, 5, 20.0, 25.0)
    assert s.channel_list().active_channels == (5,)
    with pytest.raises(ValueError, match="unknown stimulation setting 'amps'"):
        StimulationSettings.from_options({"amps": "3"})
