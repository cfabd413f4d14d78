"""The sample-chunk codec: at most 0.5 s of a trial's sample records in one compressed, columnar blob.

Layout (version 1): ``b"FSC1"``, a little-endian uint32 sample count, then zlib of the columns one after
another (``seq`` int64, the float columns float64 (``ceiling`` is the gate's ceiling on that tick), ``flags``
int64), each column contiguous so that
zlib sees runs of similar bytes. Floats are kept exactly (float64), NaN included (z1..z3 are NaN for
controllers without an observer).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

MAGIC = b"FSC1"
#: The columns of every sample record (DESIGN.md section 5), in CSV order after ``seq``.
FLOAT_COLUMNS = ("t_s", "reference_n", "force_n", "force_x_n", "force_y_n", "force_z_n", "command",
                 "stimulation", "ceiling", "z1", "z2", "z3")
COLUMNS = ("seq", *FLOAT_COLUMNS, "flags")
_HEADER = struct.Struct("<4sI")


class CodecError(ValueError):
    """A chunk is not in the format this version writes."""


def _flag_value(value: object) -> int:
    if value is None:
        return 0
    if isinstance(value, bool | int | np.integer):
        return int(value)
    raise CodecError(f"flags must be an integer bit mask, not {type(value).__name__}")


def _float_value(value: object) -> float:
    return float("nan") if value is None else float(value)


def encode(records: Sequence[Mapping[str, object]]) -> bytes:
    """Encode sample records (dicts with at least the keys of :data:`COLUMNS`)."""
    n = len(records)
    parts = [np.fromiter((int(r["seq"]) for r in records), dtype="<i8", count=n).tobytes()]
    for name in FLOAT_COLUMNS:
        column = np.fromiter((_float_value(r.get(name)) for r in records), dtype="<f8", count=n)
        parts.append(column.tobytes())
    parts.append(np.fromiter((_flag_value(r.get("flags")) for r in records), dtype="<i8", count=n).tobytes())
    return _HEADER.pack(MAGIC, n) + zlib.compress(b"".join(parts), 1)


def decode(blob: bytes) -> dict[str, np.ndarray]:
    """Decode one chunk into one array per column."""
    if len(blob) < _HEADER.size:
        raise CodecError("chunk too short")
    magic, n = _HEADER.unpack_from(blob)
    if magic != MAGIC:
        raise CodecError(f"unknown chunk format {magic!r}")
    raw = zlib.decompress(blob[_HEADER.size:])
    if len(raw) != 8 * n * len(COLUMNS):
        raise CodecError(f"chunk holds {len(raw)} bytes, expected {8 * n * len(COLUMNS)}")
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(COLUMNS):
        dtype = "<f8" if name in FLOAT_COLUMNS else "<i8"
        out[name] = np.frombuffer(raw, dtype=dtype, count=n, offset=8 * n * i)
    return out


def concatenate(chunks: Iterable[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Join decoded chunks (in order) into one set of columns; empty columns when there are none."""
    chunks = list(chunks)
    if not chunks:
        return {name: np.empty(0, dtype="<f8" if name in FLOAT_COLUMNS else "<i8") for name in COLUMNS}
    return {name: np.concatenate([c[name] for c in chunks]) for name in COLUMNS}
