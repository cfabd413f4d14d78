from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fesdash.store import codec


def _record(seq: int, t: float, **over) -> dict:
    r = {"seq": seq, "t_s": t, "reference_n": 10.0, "force_n": 9.5 + seq, "force_x_n": 1.0, "force_y_n": 2.0,
         "force_z_n": 3.0, "command": 20.0, "stimulation": 19.5, "z1": float("nan"), "z2": 0.25, "z3": -1.0,
         "flags": 0}
    r.update(over)
    return r


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(st.lists(st.tuples(st.integers(-2**62, 2**62), floats, floats, st.integers(0, 2**31)), max_size=60))
def test_round_trip_is_exact(rows):
    records = [_record(s, t, force_n=f, flags=fl) for s, t, f, fl in rows]
    out = codec.decode(codec.encode(records))
    assert list(out["seq"]) == [r["seq"] for r in records]
    assert list(out["flags"]) == [r["flags"] for r in records]
    for got, want in zip(out["force_n"], (r["force_n"] for r in records), strict=True):
        assert (math.isnan(got) and math.isnan(want)) or got == want
    assert all(math.isnan(v) for v in out["z1"])


def test_missing_optional_values_become_nan_and_zero_flags():
    rec = _record(1, 0.0)
    del rec["z3"]
    rec["flags"] = None
    out = codec.decode(codec.encode([rec]))
    assert math.isnan(out["z3"][0]) and out["flags"][0] == 0


def test_chunk_is_smaller_than_raw_json_of_a_half_second():
    records = [_record(i, i * 0.01) for i in range(50)]
    blob = codec.encode(records)
    assert len(blob) < 50 * 13 * 8  # compressed below the raw float64 size


def test_concatenate_and_empty():
    a = codec.decode(codec.encode([_record(0, 0.0), _record(1, 0.01)]))
    b = codec.decode(codec.encode([_record(2, 0.02)]))
    joined = codec.concatenate([a, b])
    assert list(joined["seq"]) == [0, 1, 2]
    assert np.allclose(joined["t_s"], [0.0, 0.01, 0.02])
    empty = codec.concatenate([])
    assert set(empty) == set(codec.COLUMNS) and all(len(v) == 0 for v in empty.values())


@pytest.mark.parametrize("blob", [b"", b"XXXX\x00\x00\x00\x00", codec.encode([_record(0, 0.0)])[:-3]])
def test_garbage_is_refused(blob):
    with pytest.raises((codec.CodecError, Exception)):
        codec.decode(blob)


def test_non_integer_flags_are_refused_naming_the_field():
    with pytest.raises(codec.CodecError, match="flags"):
        codec.encode([_record(0, 0.0, flags="clamp")])
