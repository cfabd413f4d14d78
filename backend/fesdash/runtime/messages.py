"""The typed messages that cross the pipe between the web process and the control process.

Every command is a frozen dataclass; the web side wraps it in a ``Request`` with an id and a deadline (on
``time.monotonic()``, which is one clock for every process of the machine: Linux's ``CLOCK_MONOTONIC``),
and the control process answers with a ``Reply`` of the same id. The control process refuses a request
whose deadline has passed when it gets to it (``docs/safety.md``, "Commands have deadlines"): a command the
web side has given up on is never carried out later behind its back. The station dispatches on the
message's type (``runtime.commands.HANDLERS``), never on a name.

A trial id is an ``int`` everywhere (the store's primary key); a session id too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Final


class _Unchanged:
    """``SetLimits``' marker for a limit left as it is (``None`` removes a limit). One instance per
    process: it pickles by name, so that ``is UNCHANGED`` holds on the other side of the pipe."""

    _instance: _Unchanged | None = None

    def __new__(cls) -> _Unchanged:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __reduce__(self) -> str:
        return "UNCHANGED"

    def __repr__(self) -> str:
        return "UNCHANGED"


UNCHANGED: Final = _Unchanged()

TrialId = int
SessionId = int


class Command:
    """Base of the commands (each is a frozen dataclass below)."""

    #: What the command is called in messages a clinician reads ("did not answer open session ...").
    @property
    def title(self) -> str:
        name = type(self).__name__
        return "".join(" " + c.lower() if c.isupper() else c for c in name).strip()


@dataclass(frozen=True, slots=True)
class OpenSession(Command):
    session_id: SessionId
    device: str = "virtual"
    #: The virtual participant: a preset name, a participant JSON object, or None for the station's own.
    participant_json: Any = None


@dataclass(frozen=True, slots=True)
class CloseSession(Command):
    pass


@dataclass(frozen=True, slots=True)
class ConfirmChecklist(Command):
    pass


@dataclass(frozen=True, slots=True)
class Tare(Command):
    pass


@dataclass(frozen=True, slots=True)
class SetLimits(Command):
    """A number sets the limit, None removes it (``max_stimulation_s``: back to the default), UNCHANGED
    leaves it. The limits belong to the open session: a new session starts from the station's defaults."""

    clinician_cap: float | None | _Unchanged = UNCHANGED
    force_cap_n: float | None | _Unchanged = UNCHANGED
    max_stimulation_s: float | None | _Unchanged = UNCHANGED
    electrode_area_cm2: float | None | _Unchanged = UNCHANGED

    def changes(self) -> dict[str, float | None]:
        return {name: value for name, value in (
            ("clinician_cap", self.clinician_cap), ("force_cap_n", self.force_cap_n),
            ("max_stimulation_s", self.max_stimulation_s), ("electrode_area_cm2", self.electrode_area_cm2),
        ) if not isinstance(value, _Unchanged)}


@dataclass(frozen=True, slots=True)
class StartMaxVoltageTest(Command):
    trial_id: TrialId
    start: float | None = None
    step: float | None = None
    step_duration_s: float | None = None
    ceiling: float | None = None


@dataclass(frozen=True, slots=True)
class MarkTolerance(Command):
    pass


@dataclass(frozen=True, slots=True)
class StartIdentification(Command):
    trial_id: TrialId
    mode: str = "full"
    model_json: dict | None = None


@dataclass(frozen=True, slots=True)
class StartTracking(Command):
    trial_id: TrialId
    controller: str
    parameters: dict | None = None
    reference_json: Any = None
    duration_s: float | None = None
    model_json: dict | None = None


@dataclass(frozen=True, slots=True)
class ParticipantStop(Command):
    pass


@dataclass(frozen=True, slots=True)
class Stop(Command):
    pass


@dataclass(frozen=True, slots=True)
class ReleaseEstop(Command):
    """Clears a latched e-stop (and a fault whose cause is gone)."""

    user: str


@dataclass(frozen=True, slots=True)
class ClearFault(Command):
    """Clears a latched fault once its cause is gone; never an e-stop."""

    user: str


@dataclass(frozen=True, slots=True)
class GetStatus(Command):
    pass


@dataclass(frozen=True, slots=True)
class ResetLoopStats(Command):
    pass


@dataclass(frozen=True, slots=True)
class Shutdown(Command):
    pass


#: The commands that start a procedure: their outcome is always announced by an event carrying the trial
#: id (``procedure_started`` or ``procedure_refused``), so that the store never keeps a trial the station
#: did not run as running, nor misses one it did.
PROCEDURE_STARTS = (StartMaxVoltageTest, StartIdentification, StartTracking)


@dataclass(frozen=True, slots=True)
class Request:
    id: int
    command: Command
    #: ``time.monotonic()`` after which the control process must not carry the command out.
    deadline: float = field(default_factory=lambda: time.monotonic() + 10.0)

    def expired(self, now: float | None = None) -> bool:
        return (time.monotonic() if now is None else now) > self.deadline


@dataclass(frozen=True, slots=True)
class Refusal:
    """A command the station would not carry out: a sentence a clinician understands and the HTTP code
    the web layer answers with (409 not now, 422 invalid, 504 arrived after its deadline)."""

    reason: str
    code: int = 409


@dataclass(frozen=True, slots=True)
class Reply:
    id: int
    ok: bool
    #: The station's answer (mostly its status dict) when ``ok``; a ``Refusal`` otherwise.
    payload: Any = None


@dataclass(frozen=True, slots=True)
class Estop:
    """On the e-stop pipe (read ahead of every command): who asked, and when (``time.perf_counter()`` of
    the sender, for the latency figure)."""

    source: str
    requested_perf: float | None = None
