"""The e-stop latch on disk: an emergency stop survives a crash, a ``kill -9`` and a restart.

The control process writes the file right after the output is zero (``Station.estop``), so the write
never delays the stop itself, and removes it on the explicit release only; at start-up it reads the file
before its first tick and latches again (``Station.restore_latch``). The write is atomic and durable: a
temporary file is written and fsync'd, renamed over the latch file, and the directory is fsync'd, so
that after a power cut the file is either the old latch or the new one, never half of one
(``docs/safety.md``, "The e-stop latch survives a restart").
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path

FILE_NAME = "estop.latch"
#: The control process's local e-stop socket in the same directory (``fesdash estop`` sends to it).
SOCKET_NAME = "estop.sock"


def estop_socket_path(directory: str | os.PathLike[str]) -> str:
    """The e-stop socket of the station whose state lives in ``directory`` (absolute, so that the CLI
    finds the same one from any working directory)."""
    return str((Path(directory) / SOCKET_NAME).resolve())


class EstopLatchFile:
    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self.path = self.directory / FILE_NAME

    def save(self, source: str) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        data = json.dumps({"source": source, "latched_at": time.time()}).encode()
        tmp = self.path.with_name(self.path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        self._sync_directory()

    def clear(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
            self._sync_directory()

    def load(self) -> str | None:
        """The source of the latched e-stop, or None. A file that cannot be read is a latch too: when in
        doubt, the station stays stopped."""
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError:
            return "an e-stop latch file that could not be read"
        try:
            source = json.loads(raw).get("source")
        except (ValueError, AttributeError):
            return "an e-stop latch file that could not be read"
        return str(source) if source else "an earlier e-stop"

    def _sync_directory(self) -> None:
        fd = os.open(self.directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
