"""ScienceMode2 packet framing, byte stuffing and CRC-8, exactly as Hasomed's *ScienceMode2 Description
and Protocol* v1.24 (2012-12-12) says (``shared/reference/sciencemode2/``), section 2.2, Tables 5 and 6.

A packet on the wire::

    0 start byte 0xF0
    1 stuffing byte 0x81    2 checksum XOR 0x55   ("always stuffed, therefore 2 bytes long")
    3 stuffing byte 0x81    4 data length XOR 0x55
    5 packet number         6 command             7.. command data (< 61 bytes)
    .. stop byte 0x0F

- Byte stuffing (s. 2.2): "Every constant from Table 6, except the stuffing key, is escaped with the
  stuffing byte ... The value is then XORed with the stuffing key": 0xF0, 0x0F and 0x81 anywhere from the
  packet number on become ``0x81, value ^ 0x55``; 0x55 (the key itself) is sent as it is.
- Checksum and data length "are computed from the stuffed packet number, the command and the command
  data": both are taken over the bytes as they appear on the wire between byte 4 and the stop byte.
- The checksum is "CRC-8-CCITT (x^8 + x^2 + x + 1; 0x07)". The document gives no initial value or final
  XOR; we use 0x00 and none (the plain polynomial division, the CRC-8/SMBUS parameter set), which is also
  what the open-source pyScienceMode driver sends and what its users run against real RehaStim2 devices.

Where pyScienceMode departs from the document we follow the document (see ``tests/devices/
test_sciencemode2_framing.py``, which asserts each difference): it also escapes 0x55 and 0x0A in the
command data, and it "stuffs" a special packet number or command (0x0A, 0x0F, 0x55, 0x81, 0xF0) by the XOR
alone, without the escape byte, so such a number arrives as a different number.

The checksum and length bytes sit at fixed offsets and may themselves equal 0xF0 or 0x0F after the XOR (a
CRC of 0xA5 goes out as 0xF0), so the reader below parses the header by position rather than by scanning
for special bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

START_BYTE = 0xF0
STOP_BYTE = 0x0F
STUFFING_BYTE = 0x81
STUFFING_KEY = 0x55

#: The bytes that are escaped (Table 6 "except the stuffing key").
SPECIAL_BYTES = frozenset({START_BYTE, STOP_BYTE, STUFFING_BYTE})

#: Table 5: "Command data < 61 Byte" (before stuffing).
MAX_COMMAND_DATA = 60

_HEADER_LENGTH = 5  # start, 0x81, checksum, 0x81, length
_CRC_POLY = 0x07


class FramingError(ValueError):
    """A frame that the document does not allow: the message says what is wrong with it. ``frame`` holds
    the refused frame when it was complete (a receiver answers a bad checksum with a transfer error)."""

    def __init__(self, message: str, frame: bytes | None = None) -> None:
        super().__init__(message)
        self.frame = frame


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc8(data: bytes) -> int:
    """CRC-8 with polynomial x^8 + x^2 + x + 1 (0x07), initial value 0, no reflection, no final XOR."""
    crc = 0
    for byte in data:
        crc = _CRC_TABLE[crc ^ byte]
    return crc


def stuff(data: bytes) -> bytes:
    """Escape 0xF0, 0x0F and 0x81 as ``0x81, byte ^ 0x55`` (document s. 2.2)."""
    out = bytearray()
    for byte in data:
        if byte in SPECIAL_BYTES:
            out.append(STUFFING_BYTE)
            out.append(byte ^ STUFFING_KEY)
        else:
            out.append(byte)
    return bytes(out)


def unstuff(data: bytes) -> bytes:
    """Undo :func:`stuff`. Refuses a raw start or stop byte, a stuffing byte at the end, and an escape
    whose value is not one of the escaped constants (the document escapes nothing else)."""
    out = bytearray()
    escaped = False
    for index, byte in enumerate(data):
        if escaped:
            value = byte ^ STUFFING_KEY
            if value not in SPECIAL_BYTES:
                raise FramingError(f"escape 0x81 0x{byte:02X} at byte {index} stands for 0x{value:02X}, "
                                   "which the protocol never escapes")
            out.append(value)
            escaped = False
        elif byte == STUFFING_BYTE:
            escaped = True
        elif byte in (START_BYTE, STOP_BYTE):
            raise FramingError(f"unescaped 0x{byte:02X} inside the packet at byte {index}")
        else:
            out.append(byte)
    if escaped:
        raise FramingError("the packet ends in the middle of an escape (a lone 0x81)")
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Packet:
    """A decoded packet: its number, its command and its command data (unstuffed)."""

    number: int
    command: int
    data: bytes = b""


def encode_packet(number: int, command: int, data: bytes = b"") -> bytes:
    """The bytes on the wire for one packet (Table 5)."""
    if not 0 <= number <= 255:
        raise FramingError(f"packet number must be 0..255, not {number}")
    if not 0 <= command <= 255:
        raise FramingError(f"command must be 0..255, not {command}")
    if len(data) > MAX_COMMAND_DATA:
        raise FramingError(f"command data must be shorter than 61 bytes, not {len(data)}")
    body = stuff(bytes((number, command)) + bytes(data))
    return bytes((START_BYTE, STUFFING_BYTE, crc8(body) ^ STUFFING_KEY,
                  STUFFING_BYTE, len(body) ^ STUFFING_KEY)) + body + bytes((STOP_BYTE,))


def decode_frame(frame: bytes) -> Packet:
    """Decode one whole frame, start byte to stop byte; :class:`FramingError` says why it is refused."""
    if len(frame) < _HEADER_LENGTH + 3:
        raise FramingError(f"a packet has at least 8 bytes, this one {len(frame)} (truncated)")
    if frame[0] != START_BYTE:
        raise FramingError(f"a packet starts with 0xF0, not 0x{frame[0]:02X}")
    if frame[-1] != STOP_BYTE:
        raise FramingError(f"a packet ends with 0x0F, not 0x{frame[-1]:02X} (truncated)")
    if frame[1] != STUFFING_BYTE or frame[3] != STUFFING_BYTE:
        raise FramingError("checksum and data length must each follow a stuffing byte 0x81")
    body = frame[_HEADER_LENGTH:-1]
    length = frame[4] ^ STUFFING_KEY
    if length != len(body):
        raise FramingError(f"data length says {length} bytes, the packet carries {len(body)}")
    checksum = frame[2] ^ STUFFING_KEY
    computed = crc8(body)
    if checksum != computed:
        raise FramingError(f"checksum 0x{checksum:02X} does not match the computed 0x{computed:02X}")
    raw = unstuff(body)
    if len(raw) < 2:
        raise FramingError("a packet needs a packet number and a command")
    if len(raw) - 2 > MAX_COMMAND_DATA:
        raise FramingError(f"command data must be shorter than 61 bytes, not {len(raw) - 2}")
    return Packet(raw[0], raw[1], bytes(raw[2:]))


class FrameReader:
    """Split a byte stream into packets, refusing what is malformed without ever raising.

    ``feed`` returns, in order, a :class:`Packet` for each good frame and a :class:`FramingError` for each
    bad one (stray bytes before a start byte, a second start byte inside a packet, a wrong length or
    checksum, a frame longer than the protocol allows). Incomplete frames are kept for the next call.
    """

    #: The longest frame possible: header, every body byte escaped, stop byte.
    MAX_FRAME = _HEADER_LENGTH + 2 * (2 + MAX_COMMAND_DATA) + 1

    def __init__(self) -> None:
        self._buffer = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held back as the beginning of an incomplete frame."""
        return len(self._buffer)

    def feed(self, chunk: bytes) -> list[Packet | FramingError]:
        self._buffer.extend(chunk)
        results: list[Packet | FramingError] = []
        while self._buffer:
            if self._buffer[0] != START_BYTE:
                start = self._buffer.find(START_BYTE)
                stray = len(self._buffer) if start < 0 else start
                shown = bytes(self._buffer[:min(stray, 8)]).hex(" ")
                results.append(FramingError(f"{stray} stray byte(s) outside a packet ({shown})"))
                del self._buffer[:stray]
                continue
            if len(self._buffer) < _HEADER_LENGTH:
                break
            length = self._buffer[4] ^ STUFFING_KEY
            end = _HEADER_LENGTH + length  # index of the stop byte
            # The body never contains a raw start byte: one there means the sender began a new packet
            # ("the received bytes are rejected up to the second start byte", document s. 5.2).
            restart = self._buffer.find(START_BYTE, _HEADER_LENGTH, min(end + 1, len(self._buffer)))
            if restart > 0:
                results.append(FramingError("a new start byte inside a packet: the packet was cut short"))
                del self._buffer[:restart]
                continue
            header_ok = self._buffer[1] == STUFFING_BYTE and self._buffer[3] == STUFFING_BYTE
            if end + 1 > self.MAX_FRAME or not header_ok:
                results.append(FramingError("not a packet header (0xF0 0x81 checksum 0x81 length)"))
                del self._buffer[:1]
                continue
            if len(self._buffer) < end + 1:
                break
            if self._buffer[end] != STOP_BYTE:
                results.append(FramingError(f"no stop byte where the data length ({length}) puts it: "
                                            "wrong length or truncated packet"))
                del self._buffer[:1]
                continue
            frame = bytes(self._buffer[:end + 1])
            del self._buffer[:end + 1]
            try:
                results.append(decode_frame(frame))
            except FramingError as exc:
                results.append(FramingError(str(exc), frame))
        return results
