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
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import time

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
    return port


def is_pseudo_terminal(url: str) -> bool:
    return os.path.realpath(url).startswith("/dev/pts/")


def read_available(port: serial.SerialBase, what: str) -> bytes:
    """Whatever has arrived, without waiting; a vanished port becomes a :class:`DeviceError`."""
    # On a native port, ask the line discipline how much it holds (TIOCINQ) and read only that: select()
    # and read() on an empty tty wait for the kernel's flip-buffer worker, which on a loaded machine can take
    # tens of milliseconds, and the tick must not wait. Bytes the worker has not handed over yet come on a
    # later tick. A vanished port (a hung-up pseudo-terminal, an unplugged USB adapter) fails the ioctl with
    # EIO and is reported. URL handlers (socket://, loop://) are polled with read(), timeout 0.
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
