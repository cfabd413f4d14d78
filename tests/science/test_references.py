from __future__ import annotations

import math

import pytest

from fesdash.science.references import (
    ReferenceError,
    parse_reference_spec,
    protocol_duration_s,
    reference_from_json,
    steady_state_window,
)


def _numeric_derivatives(ref, t, h=1e-5):
    d1 = (ref.value(t + h) - ref.value(t - h)) / (2 * h)
    d2 = (ref.value(t + h) - 2 * ref.value(t) + ref.value(t - h)) / (h * h)
    return d1, d2


def test_sine_is_the_papers_non_negative_sine_with_its_derivatives():
    ref = reference_from_json({"kind": "sine", "amplitude": 15, "period_s": 8})
    assert ref.value(0.0) == 0.0
    assert ref.value(4.0) == pytest.approx(15.0)
    assert ref.value(2.0) == pytest.approx(7.5)
    for t in (0.3, 1.7, 5.2, 7.9):
        r, r1, r2 = ref.derivatives(t)
        n1, n2 = _numeric_derivatives(ref, t)
        assert r == pytest.approx(ref.value(t))
        assert r1 == pytest.approx(n1, rel=1e-6, abs=1e-6)
        assert r2 == pytest.approx(n2, rel=1e-3, abs=1e-3)
    assert ref.preview(1.0, 0.1) == ref.derivatives(1.1)


def test_step_staircase_ramp_values():
    step = reference_from_json({"kind": "step", "amplitude": 10})
    assert step.value(0.0) == 10.0 and step.derivatives(3.0) == (10.0, 0.0, 0.0)
    late = reference_from_json({"kind": "step", "amplitude": 10, "start_s": 1.0})
    assert late.value(0.99) == 0.0 and late.value(1.0) == 10.0
    stairs = reference_from_json({"kind": "staircase", "levels": [5, 10, 15], "hold_s": 2})
    assert [stairs.value(t) for t in (0.0, 1.99, 2.0, 4.5, 100.0)] == [5, 5, 10, 15, 15]
    ramp = reference_from_json({"kind": "ramp", "amplitude": 10, "ramp_s": 5})
    assert ramp.value(2.5) == pytest.approx(5.0) and ramp.value(9.0) == 10.0
    assert ramp.derivatives(1.0)[1] == pytest.approx(2.0) and ramp.derivatives(6.0)[1] == 0.0


def test_csv_interpolates_and_holds_its_ends():
    ref = reference_from_json({"kind": "csv", "t_s": [0, 1, 3], "force_n": [0, 10, 6], "source": "x.csv"})
    assert ref.value(0.5) == pytest.approx(5.0)
    assert ref.value(2.0) == pytest.approx(8.0)
    assert ref.value(-1.0) == 0.0 and ref.value(10.0) == 6.0
    assert ref.derivatives(2.0)[1] == pytest.approx(-2.0)
    assert ref.to_json()["source"] == "x.csv"
    assert protocol_duration_s(ref) == 3.0


@pytest.mark.parametrize("d", [
    {"kind": "step", "amplitude": 10, "start_s": 0.5},
    {"kind": "sine", "amplitude": 15, "period_s": 8},
    {"kind": "staircase", "levels": [1.0, 2.0], "hold_s": 1.5},
    {"kind": "ramp", "amplitude": 4, "ramp_s": 2},
    {"kind": "csv", "t_s": [0, 1], "force_n": [1, 2]},
])
def test_json_round_trip(d):
    ref = reference_from_json(d)
    again = reference_from_json(ref.to_json())
    assert again == ref


@pytest.mark.parametrize("d, field", [
    ({"kind": "triangle"}, "reference.kind"),
    ({"kind": "step"}, "reference.amplitude"),
    ({"kind": "step", "amplitude": -1}, "reference.amplitude"),
    ({"kind": "step", "amplitude": "10"}, "reference.amplitude"),
    ({"kind": "sine", "amplitude": 10, "period_s": 0}, "reference.period_s"),
    ({"kind": "sine", "amplitude": 10, "period_s": 8, "phase": 1}, "reference.phase"),
    ({"kind": "staircase", "levels": [], "hold_s": 1}, "reference.levels"),
    ({"kind": "staircase", "levels": [1, math.nan], "hold_s": 1}, "reference.levels[1]"),
    ({"kind": "csv", "t_s": [0, 1], "force_n": [1]}, "reference.force_n"),
    ({"kind": "csv", "t_s": [0, 0], "force_n": [1, 2]}, "reference.t_s"),
])
def test_bad_input_names_the_field(d, field):
    with pytest.raises(ReferenceError, match=field.replace("[", r"\[").replace("]", r"\]")):
        reference_from_json(d)


def test_protocol_windows_and_durations():
    step = reference_from_json({"kind": "step", "amplitude": 10})
    sine = reference_from_json({"kind": "sine", "amplitude": 15, "period_s": 8})
    assert protocol_duration_s(step) == 7.0 and steady_state_window(step, 7.0) == (2.0, 7.0)
    assert protocol_duration_s(sine) == 16.0 and steady_state_window(sine, 16.0) == (2.0, 16.0)


def test_cli_short_forms():
    assert parse_reference_spec("step:10") == {"kind": "step", "amplitude": 10.0}
    assert parse_reference_spec("sine:15:8") == {"kind": "sine", "amplitude": 15.0, "period_s": 8.0}
    with pytest.raises(ReferenceError, match="sine:15"):
        parse_reference_spec("sine:15")
