"""The station's commands, taken between ticks on the control thread (so no lock is needed).

A command is a typed message (``runtime.messages``); ``handle`` dispatches on its type through
``HANDLERS``. Each handler answers with the station's status (or ``{"trial_id"}`` for a procedure start)
or raises ``StationRefused`` with a sentence a clinician understands and the HTTP code (409 not now, 422
the request is invalid). The preconditions of ``docs/safety.md`` are checked here, before anything is
stimulated. A procedure start that is refused is also announced as a ``procedure_refused`` event with its
trial id, so that the store settles that trial even when the web side stopped waiting for the answer.
``StationCommands`` is mixed into ``core.Station``, which owns the state and the tick.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any, TypeVar

from fesdash.runtime import events as ev
from fesdash.runtime import messages as msg
from fesdash.runtime.events import StationRefused
from fesdash.runtime.gate import DEFAULT_MAX_STIMULATION_S, MAX_STIMULATION_S_LIMIT, SafetyGate
from fesdash.runtime.loop import LatenessStats
from fesdash.runtime.monitor import InputMonitor
from fesdash.runtime.procedures.base import Procedure, check_positive
from fesdash.runtime.procedures.max_voltage import MaxVoltageTest
from fesdash.runtime.session import Session

C = TypeVar("C", bound=msg.Command)
#: The handler of each command type: ``HANDLERS[type(command)](station, command)``.
HANDLERS: dict[type[msg.Command], Callable[[Any, Any], Any]] = {}


def handles(kind: type[C]) -> Callable[[Callable[[Any, C], Any]], Callable[[Any, C], Any]]:
    def register(fn: Callable[[Any, C], Any]) -> Callable[[Any, C], Any]:
        HANDLERS[kind] = fn
        return fn
    return register


class StationCommands:
    """The commands of ``core.Station`` (see there for the attributes they use)."""

    # ---------------------------------------------------------------------------------- dispatch
    def handle(self, command: msg.Command) -> Any:
        handler = HANDLERS.get(type(command))
        if handler is None:
            raise StationRefused(f"Unknown station command {type(command).__name__}.", 422)
        try:
            return handler(self, command)
        except StationRefused as exc:
            self.refused(command, exc.reason, exc.code)
            raise

    def refused(self, command: msg.Command, reason: str, code: int) -> None:
        """A refused procedure start is announced with its trial id (see the module's doc)."""
        if isinstance(command, msg.PROCEDURE_STARTS):
            self.emit(ev.PROCEDURE_REFUSED, reason, trial_id=command.trial_id, code=code)

    def _need_session(self) -> Session:
        if self.session is None:
            raise StationRefused("No session is open on the station.", 409)
        return self.session

    @handles(msg.OpenSession)
    def cmd_open_session(self, c: msg.OpenSession) -> dict:
        if self.procedure is not None:
            raise StationRefused("A procedure is running; stop it before opening another session.", 409)
        if c.device not in ("virtual", "serial"):
            raise StationRefused(f"device must be 'virtual' or 'serial', not {c.device!r}.", 422)
        if c.device == "serial" and self.speed != 1.0:
            raise StationRefused("Real devices run in real time only; this station runs its virtual clock "
                                 f"at speed {self.speed:g} (FESDASH_VIRTUAL_SPEED).", 409)
        if self.session is not None:
            self._close_devices()
        try:
            devices = self.opener(c.device, c.participant_json, self.clock, self.period_s)
        except StationRefused:
            raise
        except (ValueError, KeyError, TypeError) as exc:
            raise StationRefused(f"The devices could not be opened: {exc}", 422) from None
        except Exception as exc:
            raise StationRefused(f"The devices could not be opened: {exc}", 409) from None
        # Every session starts from the station's defaults: a cap or dose limit set in the previous
        # session (another participant, perhaps) never applies unseen here (docs/safety.md).
        gate = SafetyGate(devices.stimulator, self.period_s, self._gate_emit, slew_per_s=self.slew_per_s,
                          ramp_down_s=self.ramp_down_s)
        monitor = InputMonitor(devices.sensor.sample_period_s, self.period_s,
                               getattr(devices.sensor, "range_n", None), start_s=self.t_s)
        self.session = Session(c.session_id, devices, gate, monitor)
        if self.estop_without_session:
            gate.estop(self.estop_without_session, self.t_s)
            self.estop_without_session = None
        self.emit(ev.SESSION_OPENED, None, device=c.device, is_virtual=bool(devices.is_virtual))
        return self.status()

    def _gate_emit(self, kind: str, reason: str | None = None, t_s: float | None = None,
                   **fields: Any) -> None:
        self.emit(kind, reason, t_s, **fields)

    @handles(msg.CloseSession)
    def cmd_close_session(self, c: msg.CloseSession) -> dict:
        s = self._need_session()
        if self.procedure is not None:
            raise StationRefused("A procedure is running; stop it before closing the session.", 409)
        if s.gate.last_written > 0:
            raise StationRefused("The stimulation is still ramping down; close the session in a moment.", 409)
        self._close_devices()
        return self.status()

    def _close_devices(self) -> None:
        s = self.session
        if s is None:
            return
        if s.gate.estop_source:
            self.estop_without_session = s.gate.estop_source
        try:
            s.devices.stimulator.stop()
        finally:
            for device in (s.devices.stimulator, s.devices.sensor):
                with contextlib.suppress(Exception):
                    device.close()
        self.emit(ev.SESSION_CLOSED, None)
        self.session = None

    @handles(msg.ConfirmChecklist)
    def cmd_confirm_checklist(self, c: msg.ConfirmChecklist) -> dict:
        s = self._need_session()
        s.checklist_confirmed = True
        self.emit(ev.STATE, "The session's checklist was confirmed.")
        return self.status()

    @handles(msg.Tare)
    def cmd_tare(self, c: msg.Tare) -> dict:
        s = self._need_session()
        if self.armed:
            raise StationRefused("Tare the sensor at rest, not while stimulating.", 409)
        s.devices.sensor.tare()
        return self.status()

    @handles(msg.SetLimits)
    def cmd_set_limits(self, c: msg.SetLimits) -> dict:
        """Set (a number) or remove (None) the clinician's cap, the force cap, the electrode area;
        ``max_stimulation_s`` None restores the default. Lowering takes effect on the next tick. The limits
        are the open session's: without one there is nothing to set them on."""
        s = self._need_session()
        changes: dict[str, Any] = {}
        for key, value in c.changes().items():
            if key == "max_stimulation_s":
                if value is None:
                    changes[key] = DEFAULT_MAX_STIMULATION_S
                    continue
                x = check_positive(key, value)
                if x > MAX_STIMULATION_S_LIMIT:
                    raise StationRefused(f"max_stimulation_s must be at most {MAX_STIMULATION_S_LIMIT:g} s "
                                         f"(the longest dose of one session), not {x:g}.", 422)
                changes[key] = x
            else:
                changes[key] = None if value is None else check_positive(key, value,
                                                                         allow_zero=key == "clinician_cap")
        for key, value in changes.items():
            setattr(s.gate, key, value)
        self.emit(ev.LIMITS, "The limits were changed.", changes=changes)
        return self.status()

    def _check_can_start(self) -> Session:
        s = self._need_session()
        if s.gate.estop_source or self.estop_without_session:
            raise StationRefused("The emergency stop is latched; a clinician must release it first.", 409)
        if s.gate.fault_reason:
            raise StationRefused(f"The station is in fault ({s.gate.fault_reason}); a clinician must clear "
                                 "it once the cause is fixed.", 409)
        if self.procedure is not None:
            what = self.procedure.kind.replace("_", " ")
            raise StationRefused(f"A {what} is already running; one procedure at a time.", 409)
        if s.gate.last_written > 0:
            raise StationRefused("The stimulation is still ramping down; start again in a moment.", 409)
        if not s.devices.is_virtual and not s.checklist_confirmed:
            raise StationRefused("Confirm the session's checklist (contraindications, consent, electrode "
                                 "placement) before any stimulation.", 409)
        if self.input_problem:
            raise StationRefused(f"The inputs are not ready: {self.input_problem}", 409)
        if s.gate.dose_exhausted:
            raise StationRefused(f"This session has reached its maximum stimulation time of "
                                 f"{s.gate.max_stimulation_s:g} s.", 409)
        return s

    def start_procedure(self, proc: Procedure) -> dict:
        """Start ``proc`` on the next tick (preconditions already checked by the caller)."""
        s = self._check_can_start()
        s.gate.test_ceiling = proc.test_ceiling
        if s.devices.button is not None:
            try:
                s.button_was_pressed = bool(s.devices.button.stop_requested())
            except Exception:
                s.button_was_pressed = False
        self.procedure = proc
        self._proc_start_s = self.t_s + self.period_s
        self._proc_stats = LatenessStats()
        self._proc_clamps0 = s.gate.clamp_count
        self.emit(ev.PROCEDURE_STARTED, None, procedure=proc.kind, parameters=proc.parameters)
        return {"trial_id": proc.trial_id}

    @handles(msg.StartMaxVoltageTest)
    def cmd_start_max_voltage_test(self, c: msg.StartMaxVoltageTest) -> dict:
        s = self._check_can_start()
        gate = s.gate
        cap = gate.device_max if gate.clinician_cap is None else min(gate.device_max, gate.clinician_cap)
        ceiling = c.ceiling
        if ceiling is not None:
            ceiling = check_positive("ceiling", ceiling)
            if ceiling > cap:
                raise StationRefused(f"ceiling {ceiling:g} is above the highest allowed intensity of {cap:g} "
                                     f"{gate.unit} (the device's range and the clinician's cap).", 422)
        proc = MaxVoltageTest(c.trial_id, self.period_s, gate.device_max, start=c.start, step=c.step,
                              step_duration_s=c.step_duration_s, ceiling=cap if ceiling is None else ceiling)
        return self.start_procedure(proc)

    @handles(msg.MarkTolerance)
    def cmd_mark_tolerance(self, c: msg.MarkTolerance) -> dict:
        if self.procedure is None or self.procedure.done:
            raise StationRefused("Marking the tolerance belongs to the max-voltage test, which is not "
                                 "running.", 409)
        self.procedure.mark_tolerance(self.t_s)
        self.emit(ev.TOLERANCE_MARKED, "The clinician marked the participant's tolerance.")
        if self.gate is not None:
            self.gate.begin_stop(self.procedure.reason or "Tolerance marked.", self.t_s)
        return self.status()

    @handles(msg.StartIdentification)
    def cmd_start_identification(self, c: msg.StartIdentification) -> dict:
        from fesdash.runtime.procedures.identification import make_identification_run
        s = self._check_can_start()
        proc = make_identification_run(c.trial_id, self.period_s, s.gate, s.max_voltage_done, c.mode,
                                       c.model_json)
        return self.start_procedure(proc)

    @handles(msg.StartTracking)
    def cmd_start_tracking(self, c: msg.StartTracking) -> dict:
        from fesdash.runtime.procedures.tracking import make_tracking_run
        s = self._check_can_start()
        proc = make_tracking_run(c.trial_id, self.period_s, s.gate, s.max_voltage_done, c.controller,
                                 c.parameters, c.reference_json, c.duration_s, c.model_json)
        return self.start_procedure(proc)

    @handles(msg.ParticipantStop)
    def cmd_participant_stop(self, c: msg.ParticipantStop) -> dict:
        self._need_session()
        if self.procedure is None or self.procedure.done:
            if self.gate is not None:
                self.gate.begin_stop("The participant asked to stop.", self.t_s)
            return self.status()
        self._participant_stop("the dashboard's participant-stop button")
        return self.status()

    @handles(msg.Stop)
    def cmd_stop(self, c: msg.Stop) -> dict:
        if self.session is None:
            return self.status()
        proc = self.procedure
        if proc is not None and not proc.done:
            proc.abort("Stopped by the clinician.", proc.partial_result())
        self.session.gate.begin_stop("Stopped by the clinician.", self.t_s)
        return self.status()

    def estop(self, source: str) -> None:
        """Zero now and latch; the procedure is aborted; the latch is kept on disk (``latch_store``).
        Never waits for anything but that one small fsync'd write, made after the output is zero."""
        gate = self.gate
        if gate is None:
            first = self.estop_without_session is None
            self.estop_without_session = self.estop_without_session or source
            if first:
                self.emit(ev.ESTOP, f"Emergency stop ({source}).", source=source)
        else:
            gate.estop(source, self.t_s)
            if self.procedure is not None:
                if not self.procedure.done:
                    self.procedure.abort(f"Emergency stop ({source}).", self.procedure.partial_result())
                self._end_procedure(self.t_s)   # the output is zero already: the procedure is over now
        self._persist_latch()

    @handles(msg.ReleaseEstop)
    def cmd_release_estop(self, c: msg.ReleaseEstop) -> dict:
        if not c.user:
            raise StationRefused("Releasing the emergency stop needs the name of the clinician.", 422)
        gate = self.gate
        if gate is not None and gate.fault_reason and self.input_problem:
            raise StationRefused(f"The cause of the fault is still present: {self.input_problem}", 409)
        if self.estop_without_session:
            self.estop_without_session = None
            self.emit(ev.RELEASE, f"Released by {c.user}.", user=c.user)
        if gate is not None and gate.latched:
            gate.release(c.user, self.t_s)
        self._persist_latch()
        return self.status()

    @handles(msg.ClearFault)
    def cmd_clear_fault(self, c: msg.ClearFault) -> dict:
        """Clear a fault (not an e-stop: that needs ``ReleaseEstop``) once its cause is gone."""
        if not c.user:
            raise StationRefused("Clearing a fault needs the name of the clinician.", 422)
        gate = self.gate
        if gate is None or not gate.fault_reason:
            raise StationRefused("There is no fault to clear.", 409)
        if gate.estop_source:
            raise StationRefused("The emergency stop is latched as well; release it (which also clears the "
                                 "fault once its cause is gone).", 409)
        if self.input_problem:
            raise StationRefused(f"The cause of the fault is still present: {self.input_problem}", 409)
        gate.release(c.user, self.t_s)
        return self.status()

    @handles(msg.GetStatus)
    def cmd_status(self, c: msg.GetStatus) -> dict:
        return self.status()

    @handles(msg.ResetLoopStats)
    def cmd_reset_loop_stats(self, c: msg.ResetLoopStats) -> dict:
        """Start the loop's lateness statistics afresh (e.g. after start-up, for a benchmark)."""
        self.stats.reset()
        return self.status()

    def shutdown(self) -> None:
        """Stimulation to zero and the devices closed (the web process went away or asked). Not an
        e-stop: nothing is latched on disk by a shutdown."""
        s = self.session
        if s is not None:
            try:
                s.gate.estop("shutdown", self.t_s)
                s.gate.apply(None, self.t_s)
            finally:
                if self.procedure is not None and not self.procedure.done:
                    self.procedure.abort("The station shut down.", self.procedure.partial_result())
                if self.procedure is not None:
                    self._end_procedure(self.t_s)
                self._close_devices()
