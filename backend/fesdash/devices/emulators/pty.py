"""A pseudo-terminal for an emulator: the emulator owns the master side, a driver opens ``path`` (the slave,
``/dev/pts/N``) exactly as it would open ``/dev/ttyUSB0``."""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import struct
import termios
import tty


class PseudoTerminal:
    """``os.openpty`` with the slave in raw mode (no echo, no line editing, bytes pass unchanged).

    The emulator keeps its own descriptor of the slave open, so the device node stays valid while drivers
    come and go, and a driver closing its end does not end the emulator.

    ``wait_for_kernel`` (the default, for tests in lock-step on virtual time): ``read`` first lets the kernel
    hand over what the driver wrote (a read on a tty waits for the kernel's flip-buffer work, even
    non-blocking). Without it (the emulators at real time, ``python -m fesdash.devices.emulators``), ``read``
    takes only what the line discipline already holds: the firmware stand-in must not wait for the host's
    kernel thread, which on a loaded station waited up to 280 ms and silenced the emulated sensor with it.
    """

    def __init__(self, wait_for_kernel: bool = True) -> None:
        self.wait_for_kernel = wait_for_kernel
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self._slave_fd)
        self.closed = False

    def read(self) -> bytes:
        """What the driver has written, without waiting."""
        if self.closed:
            return b""
        if not self.wait_for_kernel:
            try:
                waiting = struct.unpack("i", fcntl.ioctl(self.master_fd, termios.FIONREAD, b"\0\0\0\0"))[0]
                return os.read(self.master_fd, waiting) if waiting > 0 else b""
            except (BlockingIOError, InterruptedError):
                return b""
            except OSError:
                return b""
        chunks = []
        for _ in range(64):
            try:
                chunk = os.read(self.master_fd, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not chunk:
                break
            chunks.append(chunk)
            if len(chunk) < 4096:
                break
        return b"".join(chunks)

    def write(self, data: bytes) -> bool:
        """Send to the driver; False (dropped) if nobody drains the other side and the buffer is full."""
        if self.closed:
            return False
        try:
            os.write(self.master_fd, data)
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return False

    def wait_readable(self, timeout_s: float) -> bool:
        if self.closed:
            return False
        ready, _, _ = select.select([self.master_fd], [], [], timeout_s)
        return bool(ready)

    def close(self) -> None:
        """Hang up: the driver's next read or write fails, as when a USB cable is pulled."""
        if self.closed:
            return
        self.closed = True
        for fd in (self.master_fd, self._slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
