"""The station: one control tick's work and the commands taken between ticks (DESIGN.md sections 2, 3).

Each tick (``tick(k, lateness_s)``, tick time ``k h``): read the newest force sample and judge it; read the
devices' errors; check the tick's lateness, the force cap and the participant's stop; run the active
procedure's step; pass its command through the safety gate (which writes it and feeds the keep-alive);
publish one sample record. A problem with the inputs is a fault while the station is *armed* (a procedure
is running or the output is above zero): zero on this very tick, the procedure aborted with the reason,
and the fault latched until a clinician releases it. While the station is idle the same problem is shown
in the status and refuses the start of a procedure, but latches nothing.

Commands (``handle(name, kwargs)``) are taken between ticks, on the control thread, so the station needs
no lock. A refused command raises ``StationRefused`` with a sentence a clinician understands. The station
imports nothing of the web or the store: it publishes to the ``SampleBus`` it is given.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fesdash.devices.base import ForceSensor, ParticipantButton, Stimulator
from fesdash.devices.clock import ManualClock
from fesdash.runtime import events as ev
from fesdash.runtime.bus import SampleBus
from fesdash.runtime.events import StationRefused
from fesdash.runtime.gate import SafetyGate
from fesdash.runtime.loop import LatenessStats
from fesdash.runtime.monitor import InputMonitor
from fesdash.runtime.procedures.base import Procedure, Step, check_positive
from fesdash.runtime.procedures.max_voltage import MaxVoltageTest

LATE_TICK_PERIODS = 3


@dataclass
class DeviceSet:
    """What a device opener returns (the same fields as ``devices.factory.DeviceSet``)."""

    stimulator: Stimulator
    sensor: ForceSensor
    button: ParticipantButton | None
    is_virtual: bool


#: ``opener(device, participant, clock, period_s) -> DeviceSet``; ``device`` is "virtual" or "serial".
DeviceOpener = Callable[[str, Any, ManualClock, float], Any]

UNCHANGED: Any = object()


class Session:
    def __init__(self, session_id: str, devices: Any, gate: SafetyGate, monitor: InputMonitor) -> None:
        self.session_id = session_id
        self.devices = devices
        self.gate = gate
        self.monitor = monitor
        self.checklist_confirmed = False
        self.max_voltage_done = False
        self.button_was_pressed = False


class Station:
    """The runtime's state and per-tick logic. Driven by the control loop (``runtime.process``), or by
    hand in tests."""

    def __init__(self, period_s: float, bus: SampleBus, opener: DeviceOpener,
                 clock: ManualClock | None = None, *, wall_period_s: float | None = None,
                 slew_per_s: float | None = None, ramp_down_s: float = 1.0, speed: float = 1.0) -> None:
        self.period_s = float(period_s)
        self.speed = float(speed)
        self.wall_period_s = float(wall_period_s or period_s)
        self.bus = bus
        self.opener = opener
        self.clock = clock or ManualClock()
        self.slew_per_s = slew_per_s
        self.ramp_down_s = ramp_down_s
        self.session: Session | None = None
        self.procedure: Procedure | None = None
        self._proc_start_s = 0.0
        self._proc_stats = LatenessStats()
        self._proc_clamps0 = 0
        self.stats = LatenessStats()
        self.t_s = 0.0
        self.k = -1
        self.input_problem: str | None = None
        self.estop_without_session: str | None = None
        self.last_record: dict | None = None
        self._limits: dict[str, Any] = {}
        self.realtime: dict = {}     # what the control process achieved (pinning, scheduler), for status

    # ------------------------------------------------------------------------------------ events
    def emit(self, kind: str, reason: str | None = None, t_s: float | None = None, **fields: Any) -> None:
        event = {"kind": kind, "session_id": self.session.session_id if self.session else None,
                 "trial_id": self.procedure.trial_id if self.procedure else None,
                 "t_s": self.t_s if t_s is None else t_s, "reason": reason}
        event.update(fields)
        self.bus.event(event)

    # ------------------------------------------------------------------------------------- state
    @property
    def gate(self) -> SafetyGate | None:
        return self.session.gate if self.session else None

    @property
    def armed(self) -> bool:
        gate = self.gate
        return self.procedure is not None or (gate is not None and gate.last_written > 0)

    def state(self) -> str:
        gate = self.gate
        if (gate and gate.estop_source) or self.estop_without_session:
            return "estop"
        if gate and gate.fault_reason:
            return "fault"
        if self.armed:
            return "stimulating"
        return "idle"

    # -------------------------------------------------------------------------------------- tick
    def tick(self, k: int, lateness_s: float = 0.0, overrun: bool = False) -> dict | None:
        """One control tick at time ``k h``. Returns the sample record (None with no session open)."""
        self.k = k
        self.t_s = t = k * self.period_s
        if self.clock.now() < t:
            self.clock.advance(t - self.clock.now())
        self.stats.record(lateness_s, overrun)
        if self.procedure is not None:
            self._proc_stats.record(lateness_s, overrun)
        s = self.session
        if s is None:
            return None
        gate, monitor, dev = s.gate, s.monitor, s.devices
        flags = ev.FLAG_LATE if lateness_s > self.wall_period_s else 0

        # 1. Inputs: the newest force sample, device errors, lateness, force cap.
        problem = None
        try:
            sample = dev.sensor.read_latest()
        except Exception as exc:
            sample, problem = None, f"The force sensor failed: {exc}"
        problem = problem or monitor.update(sample, t)
        if sample is None:
            flags |= ev.FLAG_STALE
        if problem is None:
            problem = self._device_errors(dev)
        persistent = problem  # a late tick is a moment, not a state of the inputs: it refuses no start
        if problem is None and lateness_s > LATE_TICK_PERIODS * self.wall_period_s:
            problem = (f"The control loop ran {lateness_s * 1000:.1f} ms late (more than "
                       f"{LATE_TICK_PERIODS} periods).")
        latest = monitor.latest
        force = latest.force_n if latest is not None and math.isfinite(latest.force_n) else math.nan
        if gate.force_cap_n is not None and force > gate.force_cap_n:
            persistent = persistent or (f"The force of {force:.1f} N is above the force cap of "
                                        f"{gate.force_cap_n:g} N.")
            problem = problem or persistent
        if problem is not None and self.armed:
            self._fault(problem, t)
        self.input_problem = persistent

        # 2. The participant's own stop (acted on when it is pressed, not while it is held).
        if dev.button is not None:
            try:
                pressed = bool(dev.button.stop_requested())
            except Exception as exc:
                pressed = False
                self._fault(f"The participant's stop button failed: {exc}", t)
            running = self.procedure is not None and not self.procedure.done
            if pressed and not s.button_was_pressed and running:
                self._participant_stop("the participant's button")
            s.button_was_pressed = pressed

        # 3. The procedure's step.
        step = Step(None)
        proc = self.procedure
        if proc is not None and not proc.done and not gate.latched:
            if gate.dose_exhausted:
                proc.abort(f"The session's maximum stimulation time of {gate.max_stimulation_s:g} s has been "
                           "reached.", proc.partial_result())
            else:
                try:
                    step = proc.step(t - self._proc_start_s, force, gate.last_written, gate.ceiling)
                except StationRefused as exc:
                    proc.abort(exc.reason, proc.partial_result())
                except Exception as exc:
                    self._fault(f"The {proc.kind} failed: {type(exc).__name__}: {exc}", t)
            if proc.done and not gate.latched:
                gate.begin_stop(proc.reason or "The procedure ended.", t)

        # 4. The gate: the only way to the stimulator.
        out = gate.apply(step.command if proc is not None and not proc.done else None, t)
        flags |= out.flags
        if gate.latched and proc is not None and not proc.done:  # a fault the gate itself found
            proc.abort(gate.fault_reason or f"Emergency stop ({gate.estop_source}).", proc.partial_result())

        # 5. The sample record.
        z1, z2, z3 = step.z
        x = latest
        record = {"seq": 0, "session_id": s.session_id, "trial_id": proc.trial_id if proc else None,
                  "t_s": round(t, 9), "reference_n": _opt(step.reference_n),
                  "force_n": _opt(force), "force_x_n": _opt(x.force_x_n) if x else None,
                  "force_y_n": _opt(x.force_y_n) if x else None,
                  "force_z_n": _opt(x.force_z_n) if x else None,
                  "command": _opt(step.command) if step.command is not None else None,
                  "stimulation": out.written, "ceiling": out.ceiling,
                  "z1": _opt(z1), "z2": _opt(z2), "z3": _opt(z3), "flags": flags}
        self.bus.publish(record, t)
        self.last_record = record

        # 6. A procedure that has ended leaves once the stimulation is back at zero.
        if proc is not None and proc.done and out.written == 0.0 and not gate.ramping_down:
            self._end_procedure(t)
        return record

    def _device_errors(self, dev: Any) -> str | None:
        for name, device in (("stimulator", dev.stimulator), ("force sensor", dev.sensor)):
            try:
                err = device.poll_error()
            except Exception as exc:
                err = str(exc)
            if err:
                return f"The {name} reports: {err}"
        return None

    def _fault(self, reason: str, t_s: float) -> None:
        gate = self.gate
        if gate is None:
            return
        gate.fault(reason, t_s)
        if self.procedure is not None and not self.procedure.done:
            self.procedure.abort(reason, self.procedure.partial_result())

    def _participant_stop(self, source: str) -> None:
        proc = self.procedure
        if proc is None or proc.done:
            return
        self.emit(ev.PARTICIPANT_STOP, f"The participant asked to stop ({source}).")
        proc.participant_stop(self.t_s)
        if self.gate is not None:
            self.gate.begin_stop(proc.reason or "The participant asked to stop.", self.t_s)

    def _end_procedure(self, t_s: float) -> None:
        proc = self.procedure
        s = self.session
        assert proc is not None and s is not None
        gate = s.gate
        gate.test_ceiling = None
        if proc.kind == "max_voltage_test" and proc.outcome == "finished":
            gate.tolerated_max = (proc.result or {}).get("tolerated_max")
            s.max_voltage_done = gate.tolerated_max is not None
        result = dict(proc.result or {})
        result["loop"] = self._proc_stats.to_json()
        result["clamps"] = gate.clamp_count - self._proc_clamps0
        kind = ev.PROCEDURE_FINISHED if proc.outcome == "finished" else ev.PROCEDURE_ABORTED
        self.emit(kind, proc.reason, t_s, procedure=proc.kind, result=result)
        self.procedure = None

    # ---------------------------------------------------------------------------------- commands
    def handle(self, name: str, kwargs: dict) -> Any:
        handler = getattr(self, "cmd_" + name, None)
        if handler is None:
            raise StationRefused(f"Unknown station command {name!r}.", 422)
        return handler(**kwargs)

    def _need_session(self) -> Session:
        if self.session is None:
            raise StationRefused("No session is open on the station.", 409)
        return self.session

    def cmd_open_session(self, session_id: str, device: str = "virtual",
                         participant_json: Any = None) -> dict:
        if self.procedure is not None:
            raise StationRefused("A procedure is running; stop it before opening another session.", 409)
        if device not in ("virtual", "serial"):
            raise StationRefused(f"device must be 'virtual' or 'serial', not {device!r}.", 422)
        if device == "serial" and self.speed != 1.0:
            raise StationRefused("Real devices run in real time only; this station runs its virtual clock "
                                 f"at speed {self.speed:g} (FESDASH_VIRTUAL_SPEED).", 409)
        if self.session is not None:
            self._close_devices()
        try:
            devices = self.opener(device, participant_json, self.clock, self.period_s)
        except StationRefused:
            raise
        except (ValueError, KeyError, TypeError) as exc:
            raise StationRefused(f"The devices could not be opened: {exc}", 422) from None
        except Exception as exc:
            raise StationRefused(f"The devices could not be opened: {exc}", 409) from None
        gate = SafetyGate(devices.stimulator, self.period_s, self._gate_emit, slew_per_s=self.slew_per_s,
                          ramp_down_s=self.ramp_down_s)
        for key, value in self._limits.items():
            setattr(gate, key, value)
        monitor = InputMonitor(devices.sensor.sample_period_s, self.period_s,
                               getattr(devices.sensor, "range_n", None), start_s=self.t_s)
        self.session = Session(session_id, devices, gate, monitor)
        if self.estop_without_session:
            gate.estop(self.estop_without_session, self.t_s)
            self.estop_without_session = None
        self.emit(ev.SESSION_OPENED, None, device=device, is_virtual=bool(devices.is_virtual))
        return self.status()

    def _gate_emit(self, kind: str, reason: str | None = None, t_s: float | None = None,
                   **fields: Any) -> None:
        self.emit(kind, reason, t_s, **fields)

    def cmd_close_session(self) -> dict:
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

    def cmd_confirm_checklist(self) -> dict:
        s = self._need_session()
        s.checklist_confirmed = True
        self.emit(ev.STATE, "The session's checklist was confirmed.")
        return self.status()

    def cmd_tare(self) -> dict:
        s = self._need_session()
        if self.armed:
            raise StationRefused("Tare the sensor at rest, not while stimulating.", 409)
        s.devices.sensor.tare()
        return self.status()

    def cmd_set_limits(self, clinician_cap: Any = UNCHANGED, force_cap_n: Any = UNCHANGED,
                       max_stimulation_s: Any = UNCHANGED, electrode_area_cm2: Any = UNCHANGED) -> dict:
        """Set (a number) or remove (None) the clinician's cap, the force cap, the electrode area;
        ``max_stimulation_s`` None restores the default. Lowering takes effect on the next tick."""
        changes: dict[str, Any] = {}
        for key, value in (("clinician_cap", clinician_cap), ("force_cap_n", force_cap_n),
                           ("electrode_area_cm2", electrode_area_cm2)):
            if value is UNCHANGED:
                continue
            changes[key] = (None if value is None
                            else check_positive(key, value, allow_zero=key == "clinician_cap"))
        if max_stimulation_s is not UNCHANGED:
            from fesdash.runtime.gate import DEFAULT_MAX_STIMULATION_S
            changes["max_stimulation_s"] = (DEFAULT_MAX_STIMULATION_S if max_stimulation_s is None
                                            else check_positive("max_stimulation_s", max_stimulation_s))
        self._limits.update(changes)
        if self.session is not None:
            for key, value in changes.items():
                setattr(self.session.gate, key, value)
        self.emit(ev.LIMITS, "The limits were changed.", changes=changes)
        return self.status()

    def _check_can_start(self) -> Session:
        s = self._need_session()
        if s.gate.estop_source or self.estop_without_session:
            raise StationRefused("The emergency stop is latched; a clinician must release it first.", 409)
        if s.gate.fault_reason:
            raise StationRefused(f"The station is in fault ({s.gate.fault_reason}); a clinician must release "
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

    def cmd_start_max_voltage_test(self, trial_id: str, start: Any = None, step: Any = None,
                                   step_duration_s: Any = None, ceiling: Any = None) -> dict:
        s = self._check_can_start()
        gate = s.gate
        cap = gate.device_max if gate.clinician_cap is None else min(gate.device_max, gate.clinician_cap)
        if ceiling is not None:
            ceiling = check_positive("ceiling", ceiling)
            if ceiling > cap:
                raise StationRefused(f"ceiling {ceiling:g} is above the highest allowed intensity of {cap:g} "
                                     f"{gate.unit} (the device's range and the clinician's cap).", 422)
        proc = MaxVoltageTest(trial_id, self.period_s, gate.device_max, start=start, step=step,
                              step_duration_s=step_duration_s, ceiling=cap if ceiling is None else ceiling)
        return self.start_procedure(proc)

    def cmd_mark_tolerance(self) -> dict:
        if self.procedure is None or self.procedure.done:
            raise StationRefused("Marking the tolerance belongs to the max-voltage test, which is not "
                                 "running.", 409)
        self.procedure.mark_tolerance(self.t_s)
        self.emit(ev.TOLERANCE_MARKED, "The clinician marked the participant's tolerance.")
        if self.gate is not None:
            self.gate.begin_stop(self.procedure.reason or "Tolerance marked.", self.t_s)
        return self.status()

    def cmd_start_identification(self, trial_id: str, mode: str = "full", model_json: Any = None) -> dict:
        from fesdash.runtime.procedures.identification import make_identification_run
        s = self._check_can_start()
        proc = make_identification_run(trial_id, self.period_s, s.gate, s.max_voltage_done, mode,
                                       model_json)
        return self.start_procedure(proc)

    def cmd_start_tracking(self, trial_id: str, controller: str, parameters: dict | None = None,
                           reference_json: Any = None, duration_s: Any = None,
                           model_json: Any = None) -> dict:
        from fesdash.runtime.procedures.tracking import make_tracking_run
        s = self._check_can_start()
        proc = make_tracking_run(trial_id, self.period_s, s.gate, s.max_voltage_done, controller,
                                 parameters, reference_json, duration_s, model_json)
        return self.start_procedure(proc)

    def cmd_participant_stop(self) -> dict:
        self._need_session()
        if self.procedure is None or self.procedure.done:
            if self.gate is not None:
                self.gate.begin_stop("The participant asked to stop.", self.t_s)
            return self.status()
        self._participant_stop("the dashboard's participant-stop button")
        return self.status()

    def cmd_stop(self) -> dict:
        if self.session is None:
            return self.status()
        proc = self.procedure
        if proc is not None and not proc.done:
            proc.abort("Stopped by the clinician.", proc.partial_result())
        self.session.gate.begin_stop("Stopped by the clinician.", self.t_s)
        return self.status()

    def cmd_estop(self, source: str = "unknown") -> dict:
        self.estop(source)
        return self.status()

    def estop(self, source: str) -> None:
        """Zero now and latch; the procedure is aborted. Never waits for anything."""
        gate = self.gate
        if gate is None:
            first = self.estop_without_session is None
            self.estop_without_session = self.estop_without_session or source
            if first:
                self.emit(ev.ESTOP, f"Emergency stop ({source}).", source=source)
            return
        gate.estop(source, self.t_s)
        if self.procedure is not None:
            if not self.procedure.done:
                self.procedure.abort(f"Emergency stop ({source}).", self.procedure.partial_result())
            self._end_procedure(self.t_s)   # the output is zero already: the procedure is over now

    def cmd_release_estop(self, user: str) -> dict:
        if not user:
            raise StationRefused("Releasing the emergency stop needs the name of the clinician.", 422)
        gate = self.gate
        if self.estop_without_session:
            self.estop_without_session = None
            self.emit(ev.RELEASE, f"Released by {user}.", user=user)
        if gate is not None and gate.latched:
            if gate.fault_reason and self.input_problem:
                raise StationRefused(f"The cause of the fault is still present: {self.input_problem}", 409)
            gate.release(user, self.t_s)
        return self.status()

    def cmd_status(self) -> dict:
        return self.status()

    def cmd_reset_loop_stats(self) -> dict:
        """Start the loop's lateness statistics afresh (e.g. after start-up, for a benchmark)."""
        self.stats.reset()
        return self.status()

    def shutdown(self) -> None:
        """Stimulation to zero and the devices closed (the web process went away or asked)."""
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

    def status(self) -> dict:
        s = self.session
        gate = s.gate if s else None
        proc = self.procedure
        return {
            "state": self.state(),
            "session_id": s.session_id if s else None,
            "is_virtual": bool(s.devices.is_virtual) if s else None,
            "intensity": gate.last_written if gate else 0.0,
            "fault_reason": gate.fault_reason if gate else None,
            "estop_source": (gate.estop_source if gate else None) or self.estop_without_session,
            "input_problem": self.input_problem,
            "procedure": ({"kind": proc.kind, "trial_id": proc.trial_id, "ending": proc.done,
                           "t_s": round(self.t_s - self._proc_start_s, 6)} if proc else None),
            "checklist_confirmed": s.checklist_confirmed if s else False,
            "max_voltage_done": s.max_voltage_done if s else False,
            "limits": gate.limits() if gate else dict(self._limits),
            "t_s": round(self.t_s, 6),
            "period_s": self.period_s,
            "loop": {**self.stats.to_json(), "realtime": self.realtime},
            "bus": self.bus.stats(),
        }


def _opt(x: float | None) -> float | None:
    """NaN (nothing to show) becomes None, so that a record is valid JSON as it is."""
    if x is None or x != x:
        return None
    return float(x)
