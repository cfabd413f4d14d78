"""What the station needs of a procedure: one ``step`` per tick, and an end with a result or a reason."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fesdash.runtime.events import StationRefused

NAN = math.nan
#: Every procedure starts from rest: zero stimulation until the measured force has stayed within
#: ``REST_FORCE_N`` of zero for ``REST_HOLD_S`` (the muscle relaxes over a few seconds after a trial, and
#: identification assumes a start from rest). After ``SETTLE_TIMEOUT_S`` without rest the run is aborted.
REST_FORCE_N = 0.25
REST_HOLD_S = 0.5
SETTLE_TIMEOUT_S = 30.0


@dataclass(slots=True)
class Step:
    """One tick's request: the stimulation ``command`` (device units; None: nothing), the reference and
    the observer states to record with the sample."""

    command: float | None
    reference_n: float = NAN
    z: tuple[float, float, float] = (NAN, NAN, NAN)


@dataclass
class Procedure:
    """Base of the procedures. A subclass sets ``kind`` and implements ``on_step``; it ends itself with
    ``finish(result)`` (normal end) or ``abort(reason)``. Times are station seconds; ``t_s`` in ``step``
    is relative to the procedure's start."""

    trial_id: str
    period_s: float
    kind: str = "procedure"
    parameters: dict = field(default_factory=dict)
    #: During the max-voltage test, the ceiling of the test itself (the gate uses it instead of the
    #: participant's tolerated maximum, which is not known yet).
    test_ceiling: float | None = None
    outcome: str | None = None          # None while running, then "finished" or "aborted"
    reason: str | None = None
    result: dict | None = None
    ticks: int = 0
    settle: bool = True                 # wait for the muscle to rest before the run proper
    settled_at_s: float | None = None
    _rest_ticks: int = 0

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def step(self, t_s: float, force_n: float, applied_last: float, ceiling: float) -> Step:
        """One tick at ``t_s`` since the procedure started; ``on_step`` gets the time since it settled."""
        self.ticks += 1
        if self.settle and self.settled_at_s is None:
            at_rest = math.isfinite(force_n) and abs(force_n) <= REST_FORCE_N
            self._rest_ticks = self._rest_ticks + 1 if at_rest else 0
            if self._rest_ticks * self.period_s >= REST_HOLD_S - 1e-9:
                self.settled_at_s = t_s + self.period_s   # the run proper starts on the next tick
            elif t_s >= SETTLE_TIMEOUT_S:
                self.abort(f"The force did not return to rest (|F| <= {REST_FORCE_N:g} N) within "
                           f"{SETTLE_TIMEOUT_S:g} s (last reading {force_n:.2f} N): tare the sensor at rest "
                           "and start again.", self.partial_result())
            return Step(0.0)
        return self.on_step(t_s - (self.settled_at_s or 0.0), force_n, applied_last, ceiling)

    def on_step(self, t_s: float, force_n: float, applied_last: float, ceiling: float) -> Step:
        raise NotImplementedError

    def finish(self, result: dict, reason: str = "completed") -> None:
        if self.outcome is None:
            self.outcome, self.result, self.reason = "finished", result, reason

    def abort(self, reason: str, result: dict | None = None) -> None:
        if self.outcome is None:
            self.outcome, self.reason, self.result = "aborted", reason, result if result is not None else {}

    def participant_stop(self, t_s: float) -> None:
        """The participant asks to stop: every procedure ends at once (the gate ramps down)."""
        self.abort("The participant asked to stop.", self.partial_result())

    def mark_tolerance(self, t_s: float) -> None:
        raise StationRefused("Marking the tolerance belongs to the max-voltage test, which is not running.",
                             409)

    def partial_result(self) -> dict:
        """What is worth keeping of an unfinished run (overridden where there is something)."""
        return {}


def check_positive(name: str, value: object, *, allow_zero: bool = False) -> float:
    """``value`` as a float, or a 422 refusal naming the field."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise StationRefused(f"{name} must be a number, not {value!r}.", 422) from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise StationRefused(f"{name} must be a positive number, not {value!r}.", 422)
    return x


#: Keys of a virtual-participant file that a model JSON may also carry (read elsewhere, not refused here).
_PARTICIPANT_KEYS = frozenset({"tolerated_max", "input_noise_std", "sensor_noise_std", "fatigue", "seed"})


def model_from_json(model_json: object) -> object:
    """The session's ``HammersteinModel`` from its JSON, or a 422 refusal naming the bad key."""
    from fesdash.science.model import HammersteinModel
    try:
        return HammersteinModel.from_json(model_json, extra_keys=_PARTICIPANT_KEYS)
    except (ValueError, TypeError, KeyError) as exc:
        raise StationRefused(f"The model cannot be used: {exc}", 422) from None
