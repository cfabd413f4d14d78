"""``StationClient``: the web process's (and the CLI's) proxy to the control process (DESIGN.md section 2).

    client = StationClient(ControlConfig(period_s=0.01, speed=1.0), sinks=[recorder, hub])
    client.start()                                   # spawns the control process
    client.open_session("s1", "virtual", {"irc": ...} or "paper" or None)
    client.start_max_voltage_test("t1")              # -> {"trial_id": "t1"}; StationRefused(reason, code)
    client.estop("api")                              # never blocks, never needs auth
    client.status()                                  # cached snapshot, never waits for the loop
    client.shutdown()                                # stimulation to zero, process gone

Every command is a typed message (``runtime.messages``) sent with an id and a deadline, and acknowledged:
it returns the station's answer (mostly its status dict) or raises ``StationRefused`` with a
clinician-readable ``reason`` and an HTTP ``code`` (409 not now, 422 invalid, 504 no answer in time).
Commands are serialised by a lock; ``estop`` takes no lock that a command holds: it bumps a shared counter
(which the control loop reads every tick) and writes a small message on its own non-blocking pipe (which
wakes the loop at once), and returns.

Sample batches (lists of sample records) and events come back through ``sinks`` (objects with
``on_samples(batch)`` and ``on_event(event)``), called from the client's receiver thread in order; a sink
must not block for long (the control process drops the oldest batches if the web process falls behind).

Names follow ``contracts.md``. Additions: ``wait_for_event(kind, trial_id, timeout_s)``, ``events``
(the recent ones), ``alive``, ``restart()``, ``in_thread=True`` (tests: the same loop in a thread of this
process, on virtual time), and ``set_limits`` also takes ``electrode_area_cm2``. In ``set_limits``, a
keyword that is left out is unchanged and ``None`` removes that limit.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing as mp
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from fesdash.runtime import messages as msg
from fesdash.runtime.events import StationRefused
from fesdash.runtime.process import ControlConfig, control_main

COMMAND_TIMEOUT_S = 10.0
START_TIMEOUT_S = 60.0
_DEAD = ("The control process is not running; the station is faulted until it has been restarted.", 409)


class StationClient:
    def __init__(self, config: ControlConfig | None = None, sinks: Iterable[Any] = (), *,
                 in_thread: bool = False, keep_events: int = 2000) -> None:
        self.config = config or ControlConfig()
        self.sinks = list(sinks)
        self.in_thread = in_thread
        self._cmd_lock = threading.Lock()
        self._estop_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._events: deque[dict] = deque(maxlen=keep_events)
        self._cond = threading.Condition()
        self._status: dict = {"state": "idle", "session_id": None}
        self._alive = False
        self._worker: Any = None
        self._receiver: threading.Thread | None = None
        self._closing = False

    # ------------------------------------------------------------------------------- lifecycle
    def start(self) -> StationClient:
        if self._alive:
            return self
        ctx = mp.get_context("spawn")
        self._cmd, child_cmd = ctx.Pipe(duplex=True)
        estop_r, self._estop_w = ctx.Pipe(duplex=False)
        self._data_r, data_w = ctx.Pipe(duplex=False)
        self._estop_counter = ctx.Value("Q", 0, lock=False)
        args = (self.config, child_cmd, estop_r, data_w, self._estop_counter)
        if self.in_thread:
            self._worker = threading.Thread(target=control_main, args=(*args, True), name="fesdash-control",
                                            daemon=True)
        else:
            self._worker = ctx.Process(target=control_main, args=args, name="fesdash-control", daemon=True)
        self._worker.start()
        if not self.in_thread:  # our copies of the child's ends: closed, so that either side sees EOF
            for conn in (child_cmd, estop_r, data_w):
                conn.close()
        os.set_blocking(self._estop_w.fileno(), False)
        self._alive = True
        self._receiver = threading.Thread(target=self._receive, name="fesdash-station-rx", daemon=True)
        self._receiver.start()
        # The first answer waits for the new process to import and open its loop: seconds on a loaded
        # station, which are start-up, not a command's latency.
        self._status = self._command(msg.GetStatus(), timeout_s=START_TIMEOUT_S)
        return self

    def shutdown(self, timeout_s: float = 5.0) -> None:
        """Stimulation to zero and the control process gone."""
        if self._worker is None:
            return
        self._closing = True  # the pipe's end that follows is not a death
        if self._alive:
            with contextlib.suppress(StationRefused):
                self._command(msg.Shutdown(), timeout_s=timeout_s)
        self._worker.join(timeout_s)
        if not self.in_thread and self._worker.is_alive():
            self._worker.terminate()  # SIGTERM: the loop zeroes the stimulator on its way out
            self._worker.join(timeout_s)
        if self._receiver is not None:
            self._receiver.join(timeout_s)
        for conn in (self._cmd, self._estop_w, self._data_r):
            with contextlib.suppress(OSError):
                conn.close()
        self._alive = False
        self._worker = None
        self._closing = False

    def restart(self) -> StationClient:
        self.shutdown()
        return self.start()

    @property
    def alive(self) -> bool:
        return self._alive and self._worker is not None and self._worker.is_alive()

    @property
    def pid(self) -> int | None:
        return getattr(self._worker, "pid", None)

    def __enter__(self) -> StationClient:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    # -------------------------------------------------------------------------------- commands
    def _command(self, command: msg.Command, timeout_s: float = COMMAND_TIMEOUT_S) -> Any:
        """Send ``command`` with a deadline ``timeout_s`` from now and wait for its reply until then. At
        the deadline the control process refuses the command if it has not taken it yet; if it has, its
        outcome reaches the store through the station's events (``docs/safety.md``), so giving up here
        never leaves a stimulation unrecorded."""
        if not self.alive:
            raise StationRefused(*_DEAD)
        with self._cmd_lock:
            request = msg.Request(next(self._ids), command, time.monotonic() + timeout_s)
            try:
                self._cmd.send(request)
                while True:
                    remaining = request.deadline - time.monotonic()
                    if remaining <= 0 or not self._cmd.poll(remaining):
                        raise StationRefused(f"The control process did not answer '{command.title}' within "
                                             f"{timeout_s:g} s; what it did is in the session's record.",
                                             504)
                    reply = self._cmd.recv()
                    if isinstance(reply, msg.Reply) and reply.id == request.id:
                        break  # (replies to requests given up on earlier are dropped here)
            except (EOFError, BrokenPipeError, OSError):
                self._alive = False
                raise StationRefused(*_DEAD) from None
        if not reply.ok:
            refusal = reply.payload
            raise StationRefused(refusal.reason, refusal.code)
        payload = reply.payload
        if isinstance(payload, dict) and "state" in payload and not isinstance(command, msg.Shutdown):
            self._status = payload
        return payload

    def open_session(self, session_id: int, device: str = "virtual", participant_json: Any = None) -> dict:
        return self._command(msg.OpenSession(session_id, device, participant_json))

    def close_session(self) -> dict:
        return self._command(msg.CloseSession())

    def confirm_checklist(self) -> dict:
        return self._command(msg.ConfirmChecklist())

    def tare(self) -> dict:
        return self._command(msg.Tare())

    def set_limits(self, **limits: Any) -> dict:
        """``clinician_cap``, ``force_cap_n``, ``max_stimulation_s``, ``electrode_area_cm2``: a number sets,
        None removes (``max_stimulation_s``: back to the default), a keyword left out stays as it is."""
        try:
            command = msg.SetLimits(**limits)
        except TypeError:
            known = {"clinician_cap", "force_cap_n", "max_stimulation_s", "electrode_area_cm2"}
            unknown = set(limits) - known
            raise StationRefused(f"Unknown limit(s): {', '.join(sorted(unknown))}.", 422) from None
        return self._command(command)

    def start_max_voltage_test(self, trial_id: int, start: float | None = None, step: float | None = None,
                               step_duration_s: float | None = None, ceiling: float | None = None) -> dict:
        return self._command(msg.StartMaxVoltageTest(trial_id, start, step, step_duration_s, ceiling))

    def mark_tolerance(self) -> dict:
        return self._command(msg.MarkTolerance())

    def start_identification(self, trial_id: int, mode: str = "full", model_json: dict | None = None) -> dict:
        return self._command(msg.StartIdentification(trial_id, mode, model_json))

    def start_tracking(self, trial_id: int, controller: str, parameters: dict | None, reference_json: dict,
                       duration_s: float, model_json: dict | None) -> dict:
        return self._command(msg.StartTracking(trial_id, controller, parameters, reference_json, duration_s,
                                               model_json))

    def participant_stop(self) -> dict:
        return self._command(msg.ParticipantStop())

    def stop(self) -> dict:
        return self._command(msg.Stop())

    def release_estop(self, user: str) -> dict:
        return self._command(msg.ReleaseEstop(user))

    def clear_fault(self, user: str) -> dict:
        return self._command(msg.ClearFault(user))

    def reset_loop_stats(self) -> dict:
        return self._command(msg.ResetLoopStats())

    def refresh_status(self) -> dict:
        """A fresh status from the loop (waits for it; ``status()`` does not)."""
        return self._command(msg.GetStatus())

    # ---------------------------------------------------------------------------------- e-stop
    def estop(self, source: str = "api") -> dict:
        """Emergency stop. Never blocks and needs nothing: the control loop zeroes the stimulator the
        moment the request arrives (and on its next tick at the latest) and latches until a release."""
        requested = time.perf_counter()
        counter = getattr(self, "_estop_counter", None)
        if counter is None or not self._alive:
            return {"accepted": False, "reason": _DEAD[0]}
        counter.value += 1  # read by the loop every tick, whatever happens to the message below
        sent = False
        # Not even a short wait: another thread holding the lock is sending an e-stop right now, and the
        # counter above reaches the loop on its next tick anyway.
        if self._estop_lock.acquire(blocking=False):
            try:
                self._estop_w.send(msg.Estop(str(source)[:200], requested))
                sent = True
            except (BlockingIOError, BrokenPipeError, OSError):
                pass
            finally:
                self._estop_lock.release()
        return {"accepted": True, "sent": sent, "alive": self.alive}

    # ------------------------------------------------------------------------- data from the loop
    def _receive(self) -> None:
        while True:
            try:
                kind, item = self._data_r.recv()
            except (EOFError, OSError):
                break
            if kind == "status":
                self._status = item
                continue
            if kind == "event":
                with self._cond:
                    self._events.append(item)
                    self._cond.notify_all()
            self._deliver(kind, item)
        was_alive, self._alive = self._alive, False
        if was_alive and not self._closing:
            event = {"kind": "fault", "session_id": self._status.get("session_id"), "trial_id": None,
                     "t_s": self._status.get("t_s"), "reason": _DEAD[0]}
            with self._cond:
                self._events.append(event)
                self._cond.notify_all()
            self._deliver("event", event)

    def _deliver(self, kind: str, item: Any) -> None:
        for sink in self.sinks:
            try:
                if kind == "samples":
                    sink.on_samples(item)
                else:
                    sink.on_event(item)
            except Exception:  # a failing sink must not stop the others or the stream
                import logging
                logging.getLogger(__name__).exception("a station sink failed")

    def status(self) -> dict:
        """The latest status (state idle/stimulating/fault/estop, intensity, fault reason, virtual or real,
        limits, procedure, loop timing); pushed by the loop every 0.2 s and after every command."""
        status = dict(self._status)
        status["alive"] = self.alive
        if not status["alive"]:
            status["state"] = "fault"
            status["fault_reason"] = _DEAD[0]
        return status

    @property
    def events(self) -> list[dict]:
        with self._cond:
            return list(self._events)

    def wait_for_event(self, kind: str | Iterable[str], trial_id: str | None = None, timeout_s: float = 10.0,
                       predicate: Callable[[dict], bool] | None = None, since: int = 0) -> dict | None:
        """The first event (among the recent ones, from index ``since``) of ``kind`` (and ``trial_id``),
        waiting up to ``timeout_s``; None on timeout."""
        kinds = {kind} if isinstance(kind, str) else set(kind)

        def find() -> dict | None:
            for e in list(self._events)[since:]:
                if e["kind"] in kinds and (trial_id is None or e.get("trial_id") == trial_id) \
                        and (predicate is None or predicate(e)):
                    return e
            return None

        with self._cond:
            found = find()
            deadline = time.monotonic() + timeout_s
            while found is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not (self._alive or self._events):
                    return None
                self._cond.wait(min(remaining, 0.5))
                found = find()
                if not self._alive and found is None:
                    return None
            return found
