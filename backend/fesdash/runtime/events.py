"""Event kinds, sample flags and the refusal error of the runtime.

An event is a plain dict (so it crosses the process pipe and becomes JSON as it is):
``{"kind", "session_id", "trial_id", "t_s", "reason", ...}``; a finished procedure's event also carries
its ``result``. Every clamp, fault and state change of the safety gate becomes one (DESIGN.md section 3).
"""

from __future__ import annotations

from typing import Any

# Event kinds (the WebSocket and the trial record show them as they are).
PROCEDURE_STARTED = "procedure_started"
PROCEDURE_FINISHED = "procedure_finished"
PROCEDURE_ABORTED = "procedure_aborted"
#: A procedure start the station did not carry out (refused, or arrived after its deadline); it carries
#: the trial id of the start, so that the store settles that trial whoever was waiting for the answer.
PROCEDURE_REFUSED = "procedure_refused"
FAULT = "fault"
ESTOP = "estop"
RELEASE = "release"
CLAMP = "clamp"
STATE = "state"
STOP = "stop"
PARTICIPANT_STOP = "participant_stop"
TOLERANCE_MARKED = "tolerance_marked"
LIMITS = "limits"
SESSION_OPENED = "session_opened"
SESSION_CLOSED = "session_closed"
LOOP = "loop"

# Bits of a sample record's ``flags``: what the gate did on that tick.
FLAG_CLAMPED = 1          # the command was above the ceiling and was cut to it
FLAG_SLEW = 2             # the increase was slew-limited
FLAG_RAMP_DOWN = 4        # a normal stop is ramping the stimulation down
FLAG_ESTOP = 8            # the emergency stop is latched: zero
FLAG_FAULT = 16           # a fault is latched: zero
FLAG_STALE = 32           # no new force sample this tick (not yet a fault)
FLAG_LATE = 64            # this tick started more than one period late
FLAG_NEGATIVE = 128       # the command was below zero and was raised to zero

FLAG_NAMES = {
    FLAG_CLAMPED: "clamped", FLAG_SLEW: "slew", FLAG_RAMP_DOWN: "ramp_down", FLAG_ESTOP: "estop",
    FLAG_FAULT: "fault", FLAG_STALE: "stale", FLAG_LATE: "late", FLAG_NEGATIVE: "negative",
}


def flag_names(flags: int) -> list[str]:
    """The names of the bits set in ``flags``, e.g. ``["clamped", "slew"]``."""
    return [name for bit, name in FLAG_NAMES.items() if flags & bit]


class StationRefused(Exception):
    """A command the station will not carry out. ``reason`` is a sentence a clinician understands;
    ``code`` is the HTTP status the web layer answers with (409: not now, in this state; 422: the request
    itself is invalid)."""

    def __init__(self, reason: str, code: int = 409) -> None:
        super().__init__(reason)
        self.reason = reason
        self.code = code

    def __reduce__(self) -> tuple[Any, ...]:  # survives the pipe between the processes
        return (StationRefused, (self.reason, self.code))
