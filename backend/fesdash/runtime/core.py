"""The station: one control tick's work (DESIGN.md sections 2, 3); its commands are in ``commands``.

Each tick (``tick(k, lateness_s)``, tick time ``k h``): read the newest force sample and judge it; read the
devices' errors; check the tick's lateness, the force cap and the participant's stop; run the active
procedure's step; pass its command through the safety gate (which writes it and feeds the keep-alive);
publish one sample record. A problem with the inputs is a fault while the station is *armed* (a procedure
is running or the output is above zero): zero on this very tick, the procedure aborted with the reason,
and the fault latched until a clinician releases it. While the station is idle the same problem is shown
in the status and refuses the start of a procedure, but latches nothing.

Commands (``handle(command)``, typed messages of ``runtime.messages``) are taken between ticks, on the
control thread, so the station needs no lock. A refused command raises ``StationRefused`` with a sentence
a clinician understands. The station imports nothing of the web or the store: it publishes to the
``SampleBus`` it is given.
"""

from __future__ import annotations

import math
from typing import Any

from fesdash.devices.base import DeviceSet
from fesdash.devices.clock import ManualClock
from fesdash.runtime import events as ev
from fesdash.runtime.bus import SampleBus
from fesdash.runtime.commands import StationCommands
from fesdash.runtime.events import StationRefused
from fesdash.runtime.gate import SafetyGate
from fesdash.runtime.latch import EstopLatchFile
from fesdash.runtime.loop import LatenessStats
from fesdash.runtime.procedures.base import Procedure, Step
from fesdash.runtime.session import DeviceOpener, Session

__all__ = ["DeviceOpener", "DeviceSet", "Session", "Station"]

LATE_TICK_PERIODS = 3


class Station(StationCommands):
    """The runtime's state and per-tick logic. Driven by the control loop (``runtime.process``), or by
    hand in tests."""

    def __init__(self, period_s: float, bus: SampleBus, opener: DeviceOpener,
                 clock: ManualClock | None = None, *, wall_period_s: float | None = None,
                 slew_per_s: float | None = None, ramp_down_s: float = 1.0, speed: float = 1.0) -> None:
        self.period_s = float(period_s)
        self.speed = float(speed)
        self.wall_period_s = float(wall_period_s or period_s)
        # A late tick faults when it is late by more than LATE_TICK_PERIODS periods of the *real* period
        # (never less): off real time the devices are virtual and simulated tick by tick, so a wall-clock
        # delay changes nothing the virtual participant sees; a stall that would matter at real time
        # (e.g. 30 ms at 100 Hz) still faults, whatever the speed. (At speed 20 the wall period is 0.5 ms,
        # and three of those are ordinary scheduling jitter on a shared machine.)
        self.late_fault_s = LATE_TICK_PERIODS * max(self.period_s, self.wall_period_s)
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
        #: Where a latched e-stop is kept across restarts (None: in memory only, e.g. in tests).
        self.latch_store: EstopLatchFile | None = None
        self._latch_on_disk: str | None = None
        self.realtime: dict = {}     # what the control process achieved (pinning, scheduler), for status

    # ------------------------------------------------------------------------------------ events
    def emit(self, kind: str, reason: str | None = None, t_s: float | None = None, **fields: Any) -> None:
        event = {"kind": kind, "session_id": self.session.session_id if self.session else None,
                 "trial_id": self.procedure.trial_id if self.procedure else None,
                 "t_s": self.t_s if t_s is None else t_s, "reason": reason}
        event.update(fields)
        self.bus.event(event)

    # ------------------------------------------------------------------------------ e-stop latch
    def restore_latch(self) -> None:
        """Before the first tick: an e-stop latched by an earlier run of the control process (killed,
        crashed, restarted) is latched again, and announced; only an explicit release clears it."""
        store = self.latch_store
        saved = store.load() if store is not None else None
        if saved is None:
            return
        self._latch_on_disk = saved
        if self.gate is not None:
            self.gate.estop(saved, self.t_s)
        else:
            self.estop_without_session = saved
        self.emit(ev.ESTOP, f"Emergency stop ({saved}) restored: it was latched when the control process "
                  "stopped, and stays latched until a clinician releases it.", source=saved, restored=True)

    def _persist_latch(self) -> None:
        """Keep the file in step with the latch (written on a change only: once per e-stop)."""
        store = self.latch_store
        if store is None:
            return
        gate = self.gate
        source = (gate.estop_source if gate else None) or self.estop_without_session
        if source == self._latch_on_disk:
            return
        try:
            if source is None:
                store.clear()
            else:
                store.save(source)
            self._latch_on_disk = source
        except OSError as exc:  # the latch holds in memory; say that it would not survive a restart
            self.emit(ev.STATE, f"The e-stop latch could not be written to disk ({exc}); it holds until "
                      "the control process stops.")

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
        if problem is None and lateness_s > self.late_fault_s:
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
            "limits": gate.limits() if gate else {},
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
