"""Force references for tracking trials (MATH.md section 4, DESIGN.md section 5).

Every reference is a small frozen object with a fast scalar ``value(t_s)`` (pure Python floats: the
controllers call it every tick), ``derivatives(t_s) -> (r, r', r'')`` for the feedforward options,
``preview(t_s, ahead_s)`` (the derivatives ``ahead_s`` later: every protocol reference is known in advance)
and ``to_json()``. ``reference_from_json`` builds one from the JSON of DESIGN.md section 5 and refuses bad
input with a message naming the field. A CSV reference carries its samples inline (``t_s``, ``force_n``):
``science/`` does no I/O, so the CLI reads the file and hands the columns in.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Protocol

#: Time after the start of a step (or the start of a trial) before the steady-state window opens
#: (paper sec. 3.3: "the first 2 s is dynamic response").
TRANSIENT_S = 2.0


class ReferenceError(ValueError):
    """A reference JSON object is malformed; the message names the field and the reason."""


class Reference(Protocol):
    kind: str

    def value(self, t_s: float) -> float: ...

    def derivatives(self, t_s: float) -> tuple[float, float, float]: ...

    def preview(self, t_s: float, ahead_s: float) -> tuple[float, float, float]: ...

    def to_json(self) -> dict[str, Any]: ...


class _Base:
    kind = ""

    def preview(self, t_s: float, ahead_s: float) -> tuple[float, float, float]:
        """The reference and its derivatives ``ahead_s`` seconds from ``t_s``."""
        return self.derivatives(t_s + ahead_s)  # type: ignore[attr-defined]

    @property
    def peak_n(self) -> float:
        """The largest force the reference asks for (the station refuses one above f_max)."""
        raise NotImplementedError


@dataclass(frozen=True)
class StepReference(_Base):
    """``amplitude`` newtons from ``start_s`` on (0 before). The impulse of the jump is not fed forward."""

    amplitude: float
    start_s: float = 0.0
    kind = "step"

    def value(self, t_s: float) -> float:
        return self.amplitude if t_s >= self.start_s else 0.0

    def derivatives(self, t_s: float) -> tuple[float, float, float]:
        return (self.amplitude if t_s >= self.start_s else 0.0, 0.0, 0.0)

    @property
    def peak_n(self) -> float:
        return self.amplitude

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": "step", "amplitude": self.amplitude}
        if self.start_s:
            d["start_s"] = self.start_s
        return d


@dataclass(frozen=True)
class SineReference(_Base):
    """The paper's "sine of amplitude A", made non-negative: ``A/2 (1 - cos(2 pi t / T))`` (MATH.md s. 4)."""

    amplitude: float
    period_s: float
    kind = "sine"

    def value(self, t_s: float) -> float:
        return 0.5 * self.amplitude * (1.0 - math.cos(2.0 * math.pi * t_s / self.period_s))

    def derivatives(self, t_s: float) -> tuple[float, float, float]:
        w = 2.0 * math.pi / self.period_s
        half = 0.5 * self.amplitude
        c = math.cos(w * t_s)
        return (half * (1.0 - c), half * w * math.sin(w * t_s), half * w * w * c)

    @property
    def peak_n(self) -> float:
        return self.amplitude

    def to_json(self) -> dict[str, Any]:
        return {"kind": "sine", "amplitude": self.amplitude, "period_s": self.period_s}


@dataclass(frozen=True)
class StaircaseReference(_Base):
    """``levels[i]`` newtons during ``[i hold_s, (i+1) hold_s)``; the last level is held afterwards."""

    levels: tuple[float, ...]
    hold_s: float
    kind = "staircase"

    def value(self, t_s: float) -> float:
        if t_s < 0.0:
            return 0.0
        i = min(int(t_s / self.hold_s), len(self.levels) - 1)
        return self.levels[i]

    def derivatives(self, t_s: float) -> tuple[float, float, float]:
        return (self.value(t_s), 0.0, 0.0)

    @property
    def peak_n(self) -> float:
        return max(self.levels)

    def to_json(self) -> dict[str, Any]:
        return {"kind": "staircase", "levels": list(self.levels), "hold_s": self.hold_s}


@dataclass(frozen=True)
class RampReference(_Base):
    """0 N until ``start_s``, then linear up to ``amplitude`` over ``ramp_s`` seconds, then held."""

    amplitude: float
    ramp_s: float
    start_s: float = 0.0
    kind = "ramp"

    def value(self, t_s: float) -> float:
        x = (t_s - self.start_s) / self.ramp_s
        return 0.0 if x <= 0.0 else self.amplitude * (x if x < 1.0 else 1.0)

    def derivatives(self, t_s: float) -> tuple[float, float, float]:
        x = (t_s - self.start_s) / self.ramp_s
        slope = self.amplitude / self.ramp_s if 0.0 <= x < 1.0 else 0.0
        return (self.value(t_s), slope, 0.0)

    @property
    def peak_n(self) -> float:
        return self.amplitude

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": "ramp", "amplitude": self.amplitude, "ramp_s": self.ramp_s}
        if self.start_s:
            d["start_s"] = self.start_s
        return d


@dataclass(frozen=True)
class CsvReference(_Base):
    """A time/force table, linearly interpolated; the first value before it, the last after it.

    ``source`` is only a label (the file name the CLI read), kept for the record.
    """

    t_s: tuple[float, ...]
    force_n: tuple[float, ...]
    source: str = ""
    kind = "csv"

    def _segment(self, t_s: float) -> int:
        return bisect.bisect_right(self.t_s, t_s) - 1

    def value(self, t_s: float) -> float:
        ts, fs = self.t_s, self.force_n
        if t_s <= ts[0]:
            return fs[0]
        if t_s >= ts[-1]:
            return fs[-1]
        i = self._segment(t_s)
        return fs[i] + (fs[i + 1] - fs[i]) * (t_s - ts[i]) / (ts[i + 1] - ts[i])

    def derivatives(self, t_s: float) -> tuple[float, float, float]:
        ts, fs = self.t_s, self.force_n
        if t_s < ts[0] or t_s >= ts[-1]:
            return (self.value(t_s), 0.0, 0.0)
        i = self._segment(t_s)
        return (self.value(t_s), (fs[i + 1] - fs[i]) / (ts[i + 1] - ts[i]), 0.0)

    @property
    def peak_n(self) -> float:
        return max(self.force_n)

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": "csv", "t_s": list(self.t_s), "force_n": list(self.force_n)}
        if self.source:
            d["source"] = self.source
        return d


# ---------------------------------------------------------------------------------------------- parsing

_FIELDS = {
    "step": ({"amplitude"}, {"start_s"}),
    "sine": ({"amplitude", "period_s"}, set()),
    "staircase": ({"levels", "hold_s"}, set()),
    "ramp": ({"amplitude", "ramp_s"}, {"start_s"}),
    "csv": ({"t_s", "force_n"}, {"source"}),
}


def _number(d: dict, key: str, *, positive: bool = False, non_negative: bool = False) -> float:
    value = d[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ReferenceError(f"reference.{key}: must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ReferenceError(f"reference.{key}: must be > 0, got {value!r}")
    if non_negative and value < 0:
        raise ReferenceError(f"reference.{key}: must be >= 0 (a muscle cannot push), got {value!r}")
    return float(value)


def _numbers(d: dict, key: str) -> tuple[float, ...]:
    values = d[key]
    if not isinstance(values, list | tuple) or not values:
        raise ReferenceError(f"reference.{key}: must be a non-empty list of numbers")
    out = []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ReferenceError(f"reference.{key}[{i}]: must be a finite number, got {v!r}")
        if v < 0 and key != "t_s":
            raise ReferenceError(f"reference.{key}[{i}]: must be >= 0 (a muscle cannot push), got {v!r}")
        out.append(float(v))
    return tuple(out)


def reference_from_json(d: dict[str, Any]) -> Reference:
    """Build a reference from its JSON object (DESIGN.md section 5); errors name the field."""
    if not isinstance(d, dict):
        raise ReferenceError("reference: must be a JSON object with a 'kind'")
    kind = d.get("kind")
    if kind not in _FIELDS:
        raise ReferenceError(f"reference.kind: must be one of {sorted(_FIELDS)}, got {kind!r}")
    required, optional = _FIELDS[kind]
    for key in sorted(required):
        if key not in d:
            raise ReferenceError(f"reference.{key}: required for kind {kind!r}")
    for key in sorted(set(d) - required - optional - {"kind"}):
        raise ReferenceError(f"reference.{key}: unknown field for kind {kind!r}")
    if kind == "step":
        return StepReference(_number(d, "amplitude", non_negative=True),
                             _number(d, "start_s", non_negative=True) if "start_s" in d else 0.0)
    if kind == "sine":
        return SineReference(_number(d, "amplitude", non_negative=True),
                             _number(d, "period_s", positive=True))
    if kind == "staircase":
        return StaircaseReference(_numbers(d, "levels"), _number(d, "hold_s", positive=True))
    if kind == "ramp":
        return RampReference(_number(d, "amplitude", non_negative=True), _number(d, "ramp_s", positive=True),
                             _number(d, "start_s", non_negative=True) if "start_s" in d else 0.0)
    t_s, force_n = _numbers(d, "t_s"), _numbers(d, "force_n")
    if len(t_s) != len(force_n):
        raise ReferenceError(f"reference.force_n: has {len(force_n)} values but t_s has {len(t_s)}")
    if len(t_s) < 2:
        raise ReferenceError("reference.t_s: needs at least two samples")
    if any(b <= a for a, b in zip(t_s, t_s[1:], strict=False)):
        raise ReferenceError("reference.t_s: times must be strictly increasing")
    source = d.get("source", "")
    if not isinstance(source, str):
        raise ReferenceError("reference.source: must be a string")
    return CsvReference(t_s, force_n, source)


def parse_reference_spec(spec: str) -> dict[str, Any]:
    """The CLI's short forms: ``step:10``, ``sine:15:8``, ``ramp:10:5``, ``staircase:5,10,15:3``."""
    parts = spec.split(":")
    try:
        if parts[0] == "step" and len(parts) == 2:
            return {"kind": "step", "amplitude": float(parts[1])}
        if parts[0] == "sine" and len(parts) == 3:
            return {"kind": "sine", "amplitude": float(parts[1]), "period_s": float(parts[2])}
        if parts[0] == "ramp" and len(parts) == 3:
            return {"kind": "ramp", "amplitude": float(parts[1]), "ramp_s": float(parts[2])}
        if parts[0] == "staircase" and len(parts) == 3:
            return {"kind": "staircase", "levels": [float(x) for x in parts[1].split(",")],
                    "hold_s": float(parts[2])}
    except ValueError as exc:
        raise ReferenceError(f"reference: cannot read {spec!r}: {exc}") from None
    raise ReferenceError(f"reference: {spec!r} is not step:N, sine:N:PERIOD, ramp:N:SECONDS, "
                         "staircase:N,N,..:HOLD or a CSV file")


def protocol_duration_s(reference: Reference) -> float:
    """The paper's trial length (MATH.md s. 4): a step lasts 7 s, a sine two periods; others 7 s or
    their own length."""
    if isinstance(reference, SineReference):
        return 2.0 * reference.period_s
    if isinstance(reference, StepReference):
        return reference.start_s + 7.0
    if isinstance(reference, StaircaseReference):
        return reference.hold_s * len(reference.levels)
    if isinstance(reference, RampReference):
        return reference.start_s + reference.ramp_s + 5.0
    if isinstance(reference, CsvReference):
        return reference.t_s[-1]
    return 7.0


def steady_state_window(reference: Reference, duration_s: float) -> tuple[float, float]:
    """The steady-state window on which the paper's statistics are taken (MATH.md section 4).

    Step: 2 s after the step until the end ([2, 7] for the protocol's 7 s trial). Sine: [2 s, end]
    ([2, 16] for its two periods). Others: 2 s after the reference starts until the end.
    """
    if duration_s <= 0:
        raise ReferenceError(f"duration_s: must be > 0, got {duration_s!r}")
    start = TRANSIENT_S
    if isinstance(reference, StepReference | RampReference):
        start += reference.start_s
    return (min(start, duration_s), float(duration_s))


#: The paper's experiment protocol (sec. 3.3, MATH.md section 4): steps of 10, 15, 20 N lasting 7 s and
#: sines of 10, 15, 20 N / 8 s lasting two periods, each with its steady-state window.
PAPER_PROTOCOL: tuple[tuple[dict[str, Any], float], ...] = (
    ({"kind": "step", "amplitude": 10}, 7.0),
    ({"kind": "step", "amplitude": 15}, 7.0),
    ({"kind": "step", "amplitude": 20}, 7.0),
    ({"kind": "sine", "amplitude": 10, "period_s": 8}, 16.0),
    ({"kind": "sine", "amplitude": 15, "period_s": 8}, 16.0),
    ({"kind": "sine", "amplitude": 20, "period_s": 8}, 16.0),
)
