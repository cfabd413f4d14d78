"""A pseudo-terminal for an emulator: the emulator owns the master side, a driver opens ``path`` (the slave,
``/dev/pts/N``) exactly as it would open ``/dev/ttyUSB0``."""

from __future__ import annotations

import contextlib
import os
import select
import tty


class PseudoTerminal:
    """``os.openpty`` with the slave in raw mode (no echo, no line editing, bytes pass unchanged).

    The emulator keeps its own descriptor of the slave open, so the device node stays valid while drivers
    come and go, and a driver closing its end does not end the emulator.
    """

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self._slave_fd)
        self.closed = False

    def read(self) -> bytes:
        """What the driver has written, without waiting."""
        if self.closed:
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
