"""The ASCII line format shared by the line-protocol stimulator and force sensor (``docs/hardware.md``).

A line is printable ASCII ending in ``\\n`` (a ``\\r`` before it is ignored), at most ``MAX_LINE`` characters,
fields separated by single spaces, numbers in decimal with ``.`` as the decimal point. The first field is
one letter saying what the line is. ``#`` starts a comment line, which is ignored.
"""

from __future__ import annotations

import math

MAX_LINE = 120
DEFAULT_BAUDRATE = 115200


class LineError(ValueError):
    """A line the protocol does not allow; the message quotes it."""


class PartialLine(str):
    """The first line after opening: possibly the tail of a line sent before we listened. A receiver that
    cannot parse it drops it instead of reporting garbage."""


class LineSplitter:
    """Bytes to lines; an over-long line or a non-ASCII byte is reported as a :class:`LineError`.

    With ``lenient_first`` the first line is forgiven if it is malformed: the host may have started
    listening in the middle of a line (it is dropped silently; a good first line is kept)."""

    def __init__(self, lenient_first: bool = True) -> None:
        self._buffer = bytearray()
        self._synced = True
        self._lenient = lenient_first

    def feed(self, chunk: bytes) -> list[str | LineError]:
        self._buffer.extend(chunk)
        out: list[str | LineError] = []
        while True:
            end = self._buffer.find(b"\n")
            if end < 0:
                if len(self._buffer) > MAX_LINE:
                    if self._synced:
                        out.append(LineError(f"a line longer than {MAX_LINE} characters: "
                                             f"{bytes(self._buffer[:40])!r}..."))
                    self._buffer.clear()
                    self._synced = False
                return out
            raw = bytes(self._buffer[:end])
            del self._buffer[:end + 1]
            if not self._synced:
                self._synced = True
                continue
            first, self._lenient = self._lenient, False
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            if len(raw) > MAX_LINE or not (raw.isascii() and raw.decode("ascii").isprintable()):
                if not first:
                    out.append(LineError(f"a line longer than {MAX_LINE} characters: {raw[:40]!r}..."
                                         if len(raw) > MAX_LINE else f"non-printable bytes in a line: "
                                         f"{raw[:40]!r}"))
                continue
            text = raw.decode("ascii")
            if text and not text.startswith("#"):
                out.append(PartialLine(text) if first else text)


def number(text: str, what: str, line: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise LineError(f"{what} is not a number in {line!r}") from None
    if not math.isfinite(value):
        raise LineError(f"{what} is not finite in {line!r}")
    return value


def integer(text: str, what: str, line: str) -> int:
    if not text.isdigit():
        raise LineError(f"{what} is not a non-negative integer in {line!r}")
    return int(text)


def key_values(fields: list[str], line: str) -> dict[str, str]:
    """``key=value`` fields of an ``I`` line."""
    out = {}
    for item in fields:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise LineError(f"expected key=value, found {item!r} in {line!r}")
        out[key] = value
    return out


def fmt(value: float) -> str:
    """A number as the protocol writes it: plain decimal, no exponent, trailing zeros trimmed."""
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
