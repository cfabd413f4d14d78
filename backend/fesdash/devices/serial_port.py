"""Opening a serial port for a driver: exclusively, non-blocking, with a message a clinician understands.

PORT is anything ``serial.serial_for_url`` accepts (``/dev/ttyUSB0``, ``COM3``, ``socket://host:port``,
``loop://``). Local ports are locked (pyserial ``exclusive=True``: ``flock`` on POSIX), so a second station
on the same port is refused instead of interleaving its bytes with the first one's. URL handlers that have
no notion of a lock (``loop://``, ``socket://``) open without it.

Parity on pseudo-terminals: a pty has no parity bit, and Linux refuses ``PARENB`` on one (EINVAL; the
first pyserial open silently drops it, the second fails). A port under ``/dev/pts/`` (the emulators') is
therefore opened without parity; the bytes are the same.

Reads never block (timeout 0): the control tick takes what has arrived. Writes may wait a few
milliseconds for the driver's buffer, never longer (``write_timeout``), then count as a device fault.

The kernel's own part of a read: received bytes (from a USB-serial adapter or a pseudo-terminal) reach the
line discipline, where a read can see them, only when the kernel's "flip buffer" work has run, in a kernel
thread of its unbound workqueue (``kworker/uN:M``) at *normal* priority. On a station with a browser and a
busy process that work waited up to 76 ms (ftrace, ``docs/benchmarks.md``), and the station saw a sensor
that had sent every sample as silent. While a serial port is open, :data:`TTY_WORK` therefore runs those
threads at ``SCHED_FIFO`` priority 1: above every normal task, below the control loop (10) and the
emulators (5); the work is a few microseconds per batch of bytes. It is best effort (it needs the privilege
the loop's own real-time priority needs), re-checked every few seconds from the reads (the kernel starts new
worker threads at normal priority), undone when the last port closes, and reported in the loop's status.
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import time
from collections.abc import Callable
from pathlib import Path

import serial

from fesdash.devices.base import DeviceError

_LOCKABLE = ("Serial",)  # pyserial's native port classes (serialposix / serialwin32) honour `exclusive`


def open_serial(url: str, *, baudrate: int, parity: str = serial.PARITY_NONE,
                bytesize: int = serial.EIGHTBITS, stopbits: float = serial.STOPBITS_ONE,
                write_timeout_s: float = 0.02, what: str = "device") -> serial.SerialBase:
    """Open ``url`` for ``what`` (a name used in messages). Raises :class:`DeviceError` saying why not."""
    if not url or not url.strip():
        raise DeviceError(f"no serial port given for the {what}")
    if is_pseudo_terminal(url):
        parity = serial.PARITY_NONE
    try:
        port = serial.serial_for_url(url, do_not_open=True, baudrate=baudrate, parity=parity,
                                     bytesize=bytesize, stopbits=stopbits, timeout=0,
                                     write_timeout=write_timeout_s)
    except (ValueError, serial.SerialException) as exc:
        raise DeviceError(f"{what}: {url!r} is not a serial port pyserial can open ({exc})") from None
    if type(port).__name__ in _LOCKABLE:
        port.exclusive = True
    try:
        port.open()
    except serial.SerialException as exc:
        text = str(exc)
        if "exclusively lock" in text or "Resource temporarily unavailable" in text:
            raise DeviceError(f"{what}: port {url} is already in use by another program (another fesdash "
                              "station?); close it there first") from None
        if "No such file" in text or "could not open port" in text.lower():
            raise DeviceError(f"{what}: cannot open port {url}: is the device plugged in and the name "
                              f"right? ({text})") from None
        raise DeviceError(f"{what}: cannot open port {url}: {text}") from None
    except (OSError, termios.error) as exc:
        raise DeviceError(f"{what}: cannot open port {url}: {exc}") from None
    TTY_WORK.acquire(port)
    return port


def close_port(port: serial.SerialBase | None) -> None:
    """Close a port opened by :func:`open_serial` (quietly; twice is harmless). When the process's last
    serial port closes, the kernel's tty work goes back to normal priority."""
    if port is None:
        return
    with contextlib.suppress(serial.SerialException, OSError, TypeError, AttributeError):
        port.close()
    TTY_WORK.release(port)


def is_pseudo_terminal(url: str) -> bool:
    return os.path.realpath(url).startswith("/dev/pts/")


def read_available(port: serial.SerialBase, what: str) -> bytes:
    """Whatever has arrived, without waiting; a vanished port becomes a :class:`DeviceError`."""
    # On a native port, ask the line discipline how much it holds (TIOCINQ) and read only that: select()
    # and read() on an empty tty wait for the kernel's flip-buffer worker, which on a loaded machine can take
    # tens of milliseconds, and the tick must not wait. Bytes the worker has not handed over yet come on a
    # later tick. A vanished port (a hung-up pseudo-terminal, an unplugged USB adapter) fails the ioctl with
    # EIO and is reported. URL handlers (socket://, loop://) are polled with read(), timeout 0.
    TTY_WORK.maintain()
    if type(port).__name__ in _LOCKABLE:
        try:
            waiting = port.in_waiting
            return port.read(waiting) if waiting else b""
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            raise DeviceError(f"{what}: the serial connection was lost "
                              f"({exc or type(exc).__name__})") from None
    chunks = []
    try:
        for _ in range(64):  # bounded: at most 256 kB per tick
            chunk = port.read(4096)
            chunks.append(chunk)
            if len(chunk) < 4096:
                break
        return b"".join(chunks)
    except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
        # TypeError/AttributeError: pyserial's posix read on a port closed under it (fd gone)
        raise DeviceError(f"{what}: the serial connection was lost ({exc or type(exc).__name__})") from None


def hand_over(*ports: serial.SerialBase | None) -> None:
    """Let the kernel hand received bytes to the ports' line disciplines now (a zero-timeout select waits
    for its flip-buffer worker). For lock-step emulation on virtual time, never on a tick."""
    fds = []
    for port in ports:
        with contextlib.suppress(AttributeError, TypeError, ValueError, serial.SerialException):
            if port is not None and port.is_open:
                fds.append(port.fileno())
    if fds:
        with contextlib.suppress(OSError, ValueError):
            select.select(fds, [], [], 0)


def write_all(port: serial.SerialBase, data: bytes, what: str, timeout_s: float = 0.02) -> None:
    """Send ``data``; wait at most ``timeout_s`` for room in the driver's buffer, and only while bytes
    remain. On a native port the descriptor is written directly: pyserial's own write timeout also fires
    when the process was merely descheduled for that long after a complete write (a false "timeout" on a
    loaded machine)."""
    fd = getattr(port, "fd", None)
    if type(port).__name__ in _LOCKABLE and isinstance(fd, int):
        _write_fd(fd, data, what, timeout_s)
        return
    try:
        written = port.write(data)
    except serial.SerialTimeoutException:
        raise DeviceError(f"{what}: the device does not take data (write timed out); is it still "
                          "connected?") from None
    except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
        raise DeviceError(f"{what}: the serial connection was lost ({exc or type(exc).__name__})") from None
    if written is not None and written != len(data):
        raise DeviceError(f"{what}: only {written} of {len(data)} bytes went out")


def _write_fd(fd: int, data: bytes, what: str, timeout_s: float) -> None:
    view = memoryview(data)
    deadline = time.perf_counter() + timeout_s
    while view:
        try:
            view = view[os.write(fd, view):]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            raise DeviceError(f"{what}: the serial connection was lost ({exc})") from None
        if not view:
            return
        left = deadline - time.perf_counter()
        if left <= 0:
            raise DeviceError(f"{what}: the device does not take data (write timed out with {len(view)} of "
                              f"{len(data)} bytes left); is it still connected?")
        select.select([], [fd], [], left)


# --- the kernel's tty work -------------------------------------------------------------------------------

#: Priority of the kernel's unbound workers while a serial port is open (SCHED_FIFO; the loop runs at 10).
TTY_WORK_PRIORITY = 1
#: How often the reads look for new unbound workers (one read of kthreadd's child list, ~40 us).
TTY_WORK_CHECK_S = 2.0
_KWORKER_PREFIX = "kworker/u"   # unbound workers; the per-CPU "kworker/N:M" do not carry tty work


class TtyWorkPriority:
    """Raises the kernel's unbound workqueue threads, which move received serial bytes to the line
    discipline, to real-time priority while serial ports are open; restores them when the last one closes.

    ``proc`` and the three scheduling calls are parameters for the tests; the defaults are the system's.
    """

    def __init__(self, proc: Path = Path("/proc"), *, priority: int = TTY_WORK_PRIORITY,
                 check_s: float = TTY_WORK_CHECK_S,
                 getscheduler: Callable[[int], int] | None = None,
                 setscheduler: Callable[[int, int, object], None] | None = None,
                 getnice: Callable[[int], int] | None = None,
                 setnice: Callable[[int, int], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.proc = proc
        self.priority = priority
        self.check_s = check_s
        self._get = getscheduler or getattr(os, "sched_getscheduler", None)
        self._set = setscheduler or getattr(os, "sched_setscheduler", None)
        self._getnice = getnice or (lambda pid: os.getpriority(os.PRIO_PROCESS, pid))
        self._setnice = setnice or (lambda pid, nice: os.setpriority(os.PRIO_PROCESS, pid, nice))
        self._clock = clock
        self._ports: set[int] = set()
        self._raised: dict[int, int] = {}      # pid -> its nice value before we raised it
        self._kinds: dict[int, bool] = {}      # kernel thread pid -> is it an unbound worker
        self._next_check = 0.0
        #: what was done, for the loop's status (``runtime.loop.tune_for_realtime`` shows this dict)
        self.report: dict = {"state": "no serial port open", "priority": None, "threads": 0, "raised": 0,
                             "error": None}

    # -- the ports ---------------------------------------------------------------------------------------
    def acquire(self, port: object) -> None:
        first = not self._ports
        self._ports.add(id(port))
        if first:
            self._next_check = 0.0
            self.maintain()

    def release(self, port: object) -> None:
        if id(port) not in self._ports:
            return
        self._ports.discard(id(port))
        if not self._ports:
            self.restore()

    # -- the threads -------------------------------------------------------------------------------------
    def maintain(self) -> None:
        """While a port is open: raise any unbound worker not yet raised (at most every ``check_s``)."""
        if not self._ports or self._set is None or self._get is None:
            return
        now = self._clock()
        if now < self._next_check:
            return
        self._next_check = now + self.check_s
        workers = self._workers()
        if workers is None:
            return
        for pid in list(self._raised):
            if pid not in workers:
                del self._raised[pid]          # the kernel retired that worker
        error = None
        for pid in workers:
            try:
                if self._get(pid) == os.SCHED_FIFO:
                    continue
                nice = self._getnice(pid)
                self._set(pid, os.SCHED_FIFO, os.sched_param(self.priority))
                self._raised.setdefault(pid, nice)
            except ProcessLookupError:
                continue
            except OSError as exc:           # no CAP_SYS_NICE: the station runs without it, and says so
                error = f"{type(exc).__name__}: {exc.strerror or exc}"
                break
        self.report.update(threads=len(workers), raised=len(self._raised), error=error,
                           state="not permitted" if error else "raised",
                           priority=None if error else f"SCHED_FIFO {self.priority}")

    def restore(self) -> None:
        """Back to normal scheduling, for the workers this object raised."""
        for pid, nice in list(self._raised.items()):
            with contextlib.suppress(OSError):
                if self._comm(pid).startswith(_KWORKER_PREFIX) and self._get is not None and \
                        self._get(pid) == os.SCHED_FIFO and self._set is not None:
                    self._set(pid, os.SCHED_OTHER, os.sched_param(0))
                    self._setnice(pid, nice)
        self._raised.clear()
        self.report.update(state="restored (no serial port open)", raised=0)

    def _comm(self, pid: int) -> str:
        return (self.proc / str(pid) / "comm").read_text().strip()

    def _workers(self) -> list[int] | None:
        """The unbound kworkers: children of kthreadd (pid 2) named ``kworker/u...``. A thread's name is read
        once (pids are handed out in sequence, so a pid seen here is the same thread at the next check)."""
        try:
            children = (self.proc / "2" / "task" / "2" / "children").read_text().split()
        except OSError as exc:       # not Linux, or a kernel without CONFIG_PROC_CHILDREN
            self.report.update(state="unavailable", error=f"{type(exc).__name__}: {exc.strerror or exc}")
            return None
        known: dict[int, bool] = {}
        for text in children:
            pid = int(text)
            is_worker = self._kinds.get(pid)
            if is_worker is None:
                try:
                    is_worker = self._comm(pid).startswith(_KWORKER_PREFIX)
                except (OSError, ValueError):
                    continue
            known[pid] = is_worker
        self._kinds = known
        return [pid for pid, is_worker in known.items() if is_worker]


#: The process's one instance (ports of every driver share it).
TTY_WORK = TtyWorkPriority()


def tty_work_report() -> dict:
    """What :data:`TTY_WORK` achieved (a live dict: it changes as ports open and close)."""
    return TTY_WORK.report
