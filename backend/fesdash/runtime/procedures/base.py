"""What the station needs of a procedure: one ``step`` per tick, and an end with a result or a reason."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fesdash.runtime.events import StationRefused

NAN = math.nan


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

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def step(self, t_s: float, force_n: float, applied_last: float, ceiling: float) -> Step:
        self.ticks += 1
        return self.on_step(t_s, force_n, applied_last, ceiling)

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
