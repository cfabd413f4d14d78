"""The control process (DESIGN.md section 2): one loop that owns the devices and ticks on time.

``control_main`` is the process's body (also run in a thread by tests, on virtual time). Between ticks
the loop waits on three channels from the web process:

- the **e-stop pipe** (one-way, read first, always): a request latches the gate and zeroes the stimulator
  the moment it arrives; a shared counter that the client bumps before it writes to the pipe is checked on
  every tick as well, so an e-stop gets through even if its message could not be written;
- the **e-stop socket** (``ControlConfig.estop_socket``, a Unix datagram socket in the data directory):
  any datagram on it is an e-stop, so that ``fesdash estop`` on the station reaches this process directly,
  whatever the web process is doing; it is answered with the state;
- the **command pipe**: typed ``messages.Request`` objects (a command, an id and a deadline), answered
  with a ``messages.Reply`` of the same id; a request taken after its deadline is refused, not carried
  out (the web side has stopped waiting for it);
- its end of the **data pipe** goes the other way: sample batches, events and status snapshots, written by
  the sample bus's delivery thread, never by the tick.

If the command pipe closes (the web process went away) or the parent process changes, stimulation goes to
zero at once, what there is is flushed, and the process exits. SIGTERM does the same. At speed 0 the loop
ticks only while the station is armed (a procedure running or the output above zero) and otherwise
sleeps on its pipes, so that virtual time does not run away while nothing happens.

A latched e-stop is kept on disk (``runtime.latch``, in ``ControlConfig.state_dir``) and latched again
before the first tick of the next run of this process.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import logging
import os
import select
import signal
import socket
import struct
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler
from typing import Any

from fesdash.runtime import messages as msg
from fesdash.runtime.bus import SampleBus
from fesdash.runtime.core import Station
from fesdash.runtime.events import StationRefused
from fesdash.runtime.latch import EstopLatchFile
from fesdash.runtime.loop import make_pacer, tune_for_realtime

log = logging.getLogger(__name__)

STATUS_EVERY_S = 0.2
IDLE_WAIT_S = 0.2
SWITCH_INTERVAL_S = 0.0001


@dataclass(frozen=True)
class ControlConfig:
    """What the control process needs to start (picklable: it crosses the spawn boundary)."""

    period_s: float = 0.01
    speed: float = 1.0
    #: ``"module:attribute"`` of the device opener (a callable, or a class instantiated without
    #: arguments); None: ``devices.factory.make_opener`` over ``settings``.
    opener: str | None = None
    #: Settings overrides for ``load_settings`` (stimulator, force_sensor, virtual_participant, ...).
    settings: dict = field(default_factory=dict)
    realtime: bool = True
    batch_s: float = 0.04
    slew_per_s: float | None = None
    ramp_down_s: float = 1.0
    #: Directory of the state that must survive the process (the e-stop latch); None: memory only.
    state_dir: str | None = None
    #: Path of the local e-stop socket (``fesdash estop``); None: no socket.
    estop_socket: str | None = None


def resolve_opener(config: ControlConfig) -> Any:
    if config.opener is None:
        from fesdash.config import load_settings
        from fesdash.devices.factory import make_opener
        return make_opener(load_settings(control_period_s=config.period_s, **config.settings))
    module_name, _, attr = config.opener.partition(":")
    obj = getattr(importlib.import_module(module_name), attr)
    return obj() if isinstance(obj, type) else obj


class PipeSink:
    """The control process's only sink: everything to the web process over the data pipe, written by
    the tick itself without ever blocking it.

    Each message is pickled into a frame that ``Connection.recv`` reads on the other side, queued, and
    written with non-blocking ``os.write`` calls (what does not fit in the pipe now is written on the next
    occasion: the loop waits for the pipe to become writable between ticks). There is no delivery thread
    in the control process on purpose: a second Python thread holding the GIL while the OS preempts it
    (the web process keeps both cores busy) makes the loop wait for it, measured at up to 100 ms. When the
    web process falls behind by more than ``max_bytes``, the oldest sample batches not yet started are
    dropped and counted; events and status are never dropped. ``lossless`` (speed 0) waits instead.
    """

    def __init__(self, conn: Connection, max_bytes: int = 4_000_000, lossless: bool = False) -> None:
        self.conn = conn
        self.fd = conn.fileno()
        os.set_blocking(self.fd, False)
        self.max_bytes = max_bytes
        self.lossless = lossless
        self.broken = False
        self.dropped_batches = 0
        self._queue: deque[tuple[str, bytes]] = deque()
        self._queued_bytes = 0
        self._current = memoryview(b"")

    @property
    def pending(self) -> bool:
        return bool(self._current) or bool(self._queue)

    def _send(self, kind: str, message: tuple) -> None:
        if self.broken:
            return
        payload = ForkingPickler.dumps(message)
        frame = struct.pack("!i", len(payload)) + bytes(payload)
        self._queue.append((kind, frame))
        self._queued_bytes += len(frame)
        self.flush()
        while self._queued_bytes > self.max_bytes and not self.broken:
            if self.lossless:
                select.select([], [self.fd], [], 0.1)
                self.flush()
                continue
            for i, (k, f) in enumerate(self._queue):
                if k == "samples":
                    del self._queue[i]
                    self._queued_bytes -= len(f)
                    self.dropped_batches += 1
                    break
            else:
                break

    def flush(self) -> None:
        """Write as much as the pipe takes now."""
        while not self.broken:
            if not self._current:
                if not self._queue:
                    return
                _, frame = self._queue.popleft()
                self._queued_bytes -= len(frame)
                self._current = memoryview(frame)
            try:
                n = os.write(self.fd, self._current)
            except BlockingIOError:
                return
            except OSError:  # the web process went away
                self.broken = True
                self._queue.clear()
                return
            self._current = self._current[n:]

    def drain(self, timeout_s: float) -> None:
        """Before exiting: wait (bounded) until everything is written."""
        deadline = time.perf_counter() + timeout_s
        while self.pending and not self.broken and time.perf_counter() < deadline:
            select.select([], [self.fd], [], 0.05)
            self.flush()

    def on_samples(self, batch: list[dict]) -> None:
        self._send("samples", ("samples", batch))

    def on_event(self, event: dict) -> None:
        self._send("event", ("event", event))

    def on_status(self, status: dict) -> None:
        self._send("status", ("status", status))


class ControlLoop:
    """The loop of the control process around a ``Station``."""

    def __init__(self, config: ControlConfig, cmd_conn: Connection, estop_conn: Connection,
                 data_conn: Connection, estop_counter: Any = None, in_thread: bool = False) -> None:
        self.config = config
        self.cmd_conn = cmd_conn
        self.estop_conn = estop_conn
        self.estop_counter = estop_counter
        self._estops_seen = estop_counter.value if estop_counter is not None else 0
        self.in_thread = in_thread
        self.realtime: dict = {}
        # Imports at normal priority: a second of them at real-time priority would starve the core.
        _preload()
        opener = resolve_opener(config)
        if config.realtime and config.speed > 0 and not in_thread:
            self.realtime = tune_for_realtime()
            # Any other thread (there is none of ours) would share the GIL: let the loop thread take it
            # back within 0.1 ms instead of the default 5 ms.
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            self.realtime["switch_interval_s"] = SWITCH_INTERVAL_S
        self.sink = PipeSink(data_conn, lossless=config.speed == 0)
        self.bus = SampleBus([self.sink], batch_s=config.batch_s, deliver="inline")
        wall = config.period_s / config.speed if config.speed > 0 else config.period_s
        self.station = Station(config.period_s, self.bus, opener, wall_period_s=wall,
                               slew_per_s=config.slew_per_s, ramp_down_s=config.ramp_down_s,
                               speed=config.speed)
        self.pacer = make_pacer(config.period_s, config.speed)
        self.running = True
        self.exit_reason = ""
        self._parent = os.getppid()
        self._last_status = 0.0
        self._status_key: tuple = ()
        self._longest_tick_s = 0.0
        self._longest_wait_over_s = 0.0
        self.station.realtime = self.realtime
        self._cmd_fd = cmd_conn.fileno()
        self._fds = [estop_conn.fileno(), self._cmd_fd]
        self._estop_sock = _bind_estop_socket(config.estop_socket) if config.estop_socket else None
        if self._estop_sock is not None:
            self._fds.insert(1, self._estop_sock.fileno())
        if config.state_dir:
            self.station.latch_store = EstopLatchFile(config.state_dir)
        self.station.restore_latch()   # before the first tick: a latched e-stop stays latched

    # -------------------------------------------------------------------------------- channels
    def _take_estops(self) -> None:
        """E-stops first: every message on the e-stop pipe, then the shared counter."""
        got = False
        try:
            while self.estop_conn.poll():
                request = self.estop_conn.recv()
                source = str(getattr(request, "source", "e-stop request"))[:200]
                self.station.estop(source)
                self._estop_done(getattr(request, "requested_perf", None), source)
                got = True
        except (EOFError, OSError):
            pass
        if self._estop_sock is not None:
            got = self._take_socket_estops() or got
        if self.estop_counter is not None:
            value = self.estop_counter.value
            if value != self._estops_seen:
                self._estops_seen = value
                if not got:
                    self.station.estop("e-stop request")
                    self._estop_done(None, "e-stop request")

    def _take_socket_estops(self) -> bool:
        """Every datagram waiting on the local e-stop socket is an e-stop (its text, if any, names the
        source); each sender with an address gets the state back."""
        sock = self._estop_sock
        assert sock is not None
        got = False
        while True:
            try:
                data, address = sock.recvfrom(256)
            except (BlockingIOError, InterruptedError):
                return got
            except OSError:
                return got
            source = data.decode("utf-8", "replace").strip()[:64] or "local e-stop socket"
            self.station.estop(source)
            self._estop_done(None, source)
            got = True
            if address:
                with contextlib.suppress(OSError):
                    sock.sendto(self.station.state().encode(), address)

    def _estop_done(self, requested_perf: float | None, source: str) -> None:
        latency = None if requested_perf is None else time.perf_counter() - requested_perf
        self.station.emit("estop_latency", f"E-stop from {source} applied.", latency_s=latency)

    def _take_command(self) -> None:
        try:
            request = self.cmd_conn.recv()
        except (EOFError, OSError):
            self.stop("the web process went away (command pipe closed)")
            return
        started = time.perf_counter()
        if not isinstance(request, msg.Request):
            log.error("not a station request: %r", type(request))
            return
        command = request.command
        name = type(command).__name__
        try:
            if request.expired():
                # The web side has given up on this command: carrying it out now would stimulate (or
                # change a limit) with nobody waiting for, or recording, the outcome.
                reason = (f"The station received '{command.title}' after its deadline and did not carry it "
                          "out.")
                self.station.refused(command, reason, 504)
                reply = msg.Reply(request.id, False, msg.Refusal(reason, 504))
            elif isinstance(command, msg.Shutdown):
                self.stop("asked to shut down")
                reply = msg.Reply(request.id, True, {"state": "shutdown"})
            else:
                reply = msg.Reply(request.id, True, self.station.handle(command))
        except StationRefused as exc:
            reply = msg.Reply(request.id, False, msg.Refusal(exc.reason, exc.code))
        except Exception as exc:  # a bug must not take the loop down with stimulation on
            log.exception("command %s failed", name)
            reason = f"The station could not carry out '{command.title}': {type(exc).__name__}: {exc}"
            self.station.refused(command, reason, 500)
            reply = msg.Reply(request.id, False, msg.Refusal(reason, 500))
        with contextlib.suppress(BrokenPipeError, OSError):
            self.cmd_conn.send(reply)
        self._push_status()  # the reply carries the status already; a changed state is pushed at once
        took = time.perf_counter() - started
        slowest = self.realtime.setdefault("slowest_command", {"name": None, "ms": 0.0})
        if took * 1e3 > slowest["ms"]:
            slowest.update(name=name, ms=round(took * 1e3, 3))
        if took > self.config.period_s and not self.station.armed:
            self.pacer.resync()  # a slow command while idle (opening devices) is not a late tick

    def io(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for e-stops and commands, and take them (e-stops first)."""
        self._take_estops()
        sink = self.sink
        if sink.pending:
            sink.flush()
        # select.select, not multiprocessing.connection.wait: the latter polls in whole milliseconds
        # (rounded up), which would make every tick up to 1 ms late; select takes microseconds.
        # The data pipe is not waited on for writing: while the web process drains it slowly, "writable"
        # would return at once again and again, a busy loop at real-time priority that the kernel ends by
        # throttling the whole core (measured: stalls of 0.4 to 0.9 s at 1 kHz). What is pending is
        # written at the next occasion instead (every tick and every wait).
        t_wait = time.perf_counter()
        try:
            ready, _, _ = select.select(self._fds, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            ready = [self._cmd_fd]
        over = time.perf_counter() - t_wait - timeout_s
        if over > self._longest_wait_over_s:   # how much longer than asked the OS kept us waiting
            self._longest_wait_over_s = over
            self.realtime["longest_wait_overshoot_ms"] = round(over * 1e3, 3)
        if ready:
            self._take_estops()
            if self._cmd_fd in ready and self.running:
                self._take_command()
        if not self.in_thread and os.getppid() != self._parent:
            self.stop("the parent process died")

    def _push_status(self, force: bool = False) -> None:
        """A status snapshot every ``STATUS_EVERY_S``, and at once when the state or procedure changes."""
        now = time.perf_counter()
        station = self.station
        proc = station.procedure
        key = (station.state(), proc.trial_id if proc else None, proc.done if proc else None,
               station.session.session_id if station.session else None, station.input_problem)
        if force or key != self._status_key or now - self._last_status >= STATUS_EVERY_S:
            self._last_status = now
            self._status_key = key
            status = self.station.status()
            self.bus.status(status)

    def stop(self, reason: str) -> None:
        if self.running:
            self.running = False
            self.exit_reason = reason

    # ------------------------------------------------------------------------------------ loop
    def run(self) -> None:
        gc.collect()
        gc.freeze()
        speed0 = self.config.speed == 0
        station = self.station
        pacer = self.pacer
        pacer.start()
        try:
            while self.running:
                if speed0 and not station.armed:
                    self.io(IDLE_WAIT_S)
                    self._push_status()
                    continue
                k, lateness, overrun = pacer.wait(self.io)
                if not self.running:
                    break
                self._take_estops()
                t_tick = time.perf_counter()
                station.tick(k, lateness, overrun)
                self._push_status()
                took = time.perf_counter() - t_tick
                if took > self._longest_tick_s:
                    self._longest_tick_s = took
                    self.realtime["longest_tick_ms"] = round(took * 1e3, 3)
        finally:
            self._shutdown()

    def _shutdown(self) -> None:
        try:
            self.station.shutdown()
        except Exception:
            log.exception("shutting the station down")
        if self.exit_reason:
            self.station.emit("shutdown", f"The control process stopped: {self.exit_reason}.")
        self._push_status(force=True)
        self.bus.close(timeout_s=2.0)
        self.sink.drain(timeout_s=2.0)
        if self._estop_sock is not None:
            with contextlib.suppress(OSError):
                self._estop_sock.close()
            with contextlib.suppress(OSError):
                os.unlink(str(self.config.estop_socket))


def _bind_estop_socket(path: str) -> socket.socket | None:
    """The local e-stop socket, readable and writable by this user only (``fesdash estop`` runs on the
    station as the same user). A stale socket file of a dead run is replaced. If it cannot be bound the
    loop runs without it (the web e-stop and the stimulator's own switch still stop)."""
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        old_umask = os.umask(0o177)
        try:
            sock.bind(path)
        finally:
            os.umask(old_umask)
        sock.setblocking(False)
        return sock
    except OSError:
        log.exception("the local e-stop socket %s could not be bound", path)
        return None


def _preload() -> None:
    """Import what the procedures need before the loop starts, so that no command pays for an import."""
    import fesdash.runtime.procedures.identification  # noqa: F401
    import fesdash.runtime.procedures.tracking  # noqa: F401
    import fesdash.science.controllers  # noqa: F401
    import fesdash.science.identification  # noqa: F401
    import fesdash.science.metrics  # noqa: F401
    import fesdash.science.references  # noqa: F401


def control_main(config: ControlConfig, cmd_conn: Connection, estop_conn: Connection, data_conn: Connection,
                 estop_counter: Any = None, in_thread: bool = False) -> None:
    """The control process's entry point (``multiprocessing`` spawn target)."""
    if not in_thread:
        logging.basicConfig(level=logging.WARNING, format="fesdash-control %(levelname)s %(message)s")
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the web process decides; its exit closes the pipe
    loop = ControlLoop(config, cmd_conn, estop_conn, data_conn, estop_counter, in_thread)
    if not in_thread and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: loop.stop("terminated (SIGTERM)"))
    loop.run()
    with contextlib.suppress(OSError):
        data_conn.close()
