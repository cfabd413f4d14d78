"""ScienceMode2 commands for the stimulation part of the RehaStim2 (document sections 3 and 4), both
directions, and the meaning of their result and error codes (section 5.1).

Byte order of two-byte fields: the document's general remark says "little endian", but every two-byte
field in the command tables is listed MSB first (InitChannelListMode byte 11 "Main stimulation interval
coded MSB", byte 12 LSB; StartChannelListMode bytes 8/9 "Pulse width MSB/LSB"). The tables are specific
and pyScienceMode, used with real devices, sends MSB first too, so we follow the tables.

Result codes are signed bytes: -1 travels as 0xFF, -8 as 0xF8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from fesdash.devices.sciencemode2.framing import FramingError, Packet, encode_packet

#: The protocol version the emulator announces and the driver accepts by default (pyScienceMode: 0x01).
PROTOCOL_VERSION = 1

#: Table 7.
INIT_REPETITION_S = 0.5
WATCHDOG_TIMEOUT_S = 1.2
MAX_RESPONSE_S = 0.1

#: Table 1 and the command tables.
MAX_PULSE_WIDTH_US = 500
MAX_CURRENT_MA = 130
CHANNELS = range(1, 9)
#: "in the current software version the minimum main stimulation interval is 8 ms" (InitChannelListMode).
MIN_INTERVAL_MS = 8.0


class Command(IntEnum):
    """Section 3, the connection, mode and stimulation commands."""

    INIT = 1
    INIT_ACK = 2
    UNKNOWN_COMMAND = 3
    WATCHDOG = 4
    GET_STIMULATION_MODE = 10
    GET_STIMULATION_MODE_ACK = 11
    INIT_CHANNEL_LIST_MODE = 30
    INIT_CHANNEL_LIST_MODE_ACK = 31
    START_CHANNEL_LIST_MODE = 32
    START_CHANNEL_LIST_MODE_ACK = 33
    STOP_CHANNEL_LIST_MODE = 34
    STOP_CHANNEL_LIST_MODE_ACK = 35
    SINGLE_PULSE = 36
    SINGLE_PULSE_ACK = 37
    STIMULATION_ERROR = 38


#: The acknowledgement each PC command receives (the Watchdog has none).
ACK_OF = {
    Command.GET_STIMULATION_MODE: Command.GET_STIMULATION_MODE_ACK,
    Command.INIT_CHANNEL_LIST_MODE: Command.INIT_CHANNEL_LIST_MODE_ACK,
    Command.START_CHANNEL_LIST_MODE: Command.START_CHANNEL_LIST_MODE_ACK,
    Command.STOP_CHANNEL_LIST_MODE: Command.STOP_CHANNEL_LIST_MODE_ACK,
    Command.SINGLE_PULSE: Command.SINGLE_PULSE_ACK,
}


class StimulationMode(IntEnum):
    """GetStimulationModeAck byte 8."""

    START = 0
    INITIALIZED = 1
    STARTED = 2


# Section 5.1: what each result code of an acknowledgement means.
RESULT_OK = 0
TRANSFER_ERROR = -1
PARAMETER_ERROR = -2
WRONG_MODE_ERROR = -3
INCOMPATIBLE_VERSION = -5
BUSY_ERROR = -8

RESULT_MEANINGS = {
    RESULT_OK: "no error",
    TRANSFER_ERROR: "transfer error (the checksum or data length did not match the packet)",
    PARAMETER_ERROR: "parameter error (a parameter out of range, or too many or too few parameters)",
    WRONG_MODE_ERROR: "wrong mode error (the command cannot be processed in the present mode)",
    -4: "MOTOmed connection error",
    INCOMPATIBLE_VERSION: "incompatible protocol version",
    -6: "invalid MOTOmed trainer",
    -7: "MOTOmed busy error",
    BUSY_ERROR: "busy error (the RehaStim2 is still processing the last command)",
}

#: StimulationError byte 7 (section 4.3): the device has stopped and gone back to start mode.
STIMULATION_ERRORS = {
    -1: "the emergency switch is activated or not connected",
    -2: "electrode error (an electrode is off or its cable is broken; skin resistance out of range)",
    -3: "stimulation module error",
}


def result_meaning(code: int) -> str:
    return RESULT_MEANINGS.get(code, f"undocumented result code {code}")


def stimulation_error_meaning(code: int) -> str:
    return STIMULATION_ERRORS.get(code, f"undocumented stimulation error code {code}")


def signed(byte: int) -> int:
    return byte - 256 if byte >= 128 else byte


def unsigned(value: int) -> int:
    if not -128 <= value <= 255:
        raise FramingError(f"{value} does not fit in one byte")
    return value & 0xFF


# --- parameter sets ---------------------------------------------------------------------------------


def _coded(value_ms: float, offset_ms: float, what: str, low: int, high: int) -> int:
    coded = (value_ms - offset_ms) / 0.5
    if not math.isfinite(coded) or abs(coded - round(coded)) > 1e-9 or not low <= round(coded) <= high:
        raise ValueError(f"{what} must be {offset_ms + low * 0.5}..{offset_ms + high * 0.5} ms in steps of "
                         f"0.5 ms, not {value_ms}")
    return round(coded)


@dataclass(frozen=True, slots=True)
class ChannelListConfig:
    """InitChannelListMode's parameters (Table 2, section 4.3)."""

    active_channels: tuple[int, ...]
    main_interval_ms: float                       # t1 = coded * 0.5 ms + 1 ms; 1.0 = one-shot mode
    inter_pulse_interval_ms: float = 8.0          # t2 = coded * 0.5 ms + 1.5 ms (doublets, triplets)
    low_frequency_channels: tuple[int, ...] = ()
    low_frequency_factor: int = 0                 # 0..7: skip that many periods on those channels
    channel_execution: int = 0                    # 0 fixed 1.5 ms slots, 1 as fast as possible

    def __post_init__(self) -> None:
        for name in ("active_channels", "low_frequency_channels"):
            channels = getattr(self, name)
            if any(c not in CHANNELS for c in channels) or len(set(channels)) != len(channels):
                raise ValueError(f"{name} must be distinct channel numbers 1..8, not {channels}")
        if not self.active_channels:
            raise ValueError("active_channels must name at least one channel")
        if not 0 <= self.low_frequency_factor <= 7:
            raise ValueError(f"low_frequency_factor must be 0..7, not {self.low_frequency_factor}")
        if self.channel_execution not in (0, 1):
            raise ValueError(f"channel_execution must be 0 or 1, not {self.channel_execution}")
        _ = (self.coded_main_interval, self.coded_inter_pulse_interval)  # refuse values that do not code

    @property
    def coded_main_interval(self) -> int:
        return _coded(self.main_interval_ms, 1.0, "main_interval_ms", 0, 2048)

    @property
    def coded_inter_pulse_interval(self) -> int:
        return _coded(self.inter_pulse_interval_ms, 1.5, "inter_pulse_interval_ms", 0, 255)


@dataclass(frozen=True, slots=True)
class ChannelPulse:
    """StartChannelListMode's four bytes per active channel."""

    pulse_width_us: int
    current_ma: int
    mode: int = 0            # 0 single pulse, 1 doublet, 2 triplet

    def __post_init__(self) -> None:
        if not 0 <= self.pulse_width_us <= MAX_PULSE_WIDTH_US:
            raise ValueError(f"pulse_width_us must be 0..{MAX_PULSE_WIDTH_US}, not {self.pulse_width_us}")
        if not 0 <= self.current_ma <= MAX_CURRENT_MA:
            raise ValueError(f"current_ma must be 0..{MAX_CURRENT_MA}, not {self.current_ma}")
        if self.mode not in (0, 1, 2):
            raise ValueError(f"mode must be 0 (single), 1 (doublet) or 2 (triplet), not {self.mode}")


def channel_bits(channels: tuple[int, ...]) -> int:
    """Bit 0 is channel 1, ..., bit 7 is channel 8."""
    bits = 0
    for channel in channels:
        bits |= 1 << (channel - 1)
    return bits


def channels_of(bits: int) -> tuple[int, ...]:
    return tuple(c for c in CHANNELS if bits & (1 << (c - 1)))


# --- PC to RehaStim2 ------------------------------------------------------------------------------------


def init_ack(number: int, result: int = RESULT_OK) -> bytes:
    """InitAck echoes the number of the device's Init packet."""
    return encode_packet(number, Command.INIT_ACK, bytes((unsigned(result),)))


def watchdog(number: int) -> bytes:
    return encode_packet(number, Command.WATCHDOG)


def get_stimulation_mode(number: int) -> bytes:
    return encode_packet(number, Command.GET_STIMULATION_MODE)


def init_channel_list_mode_data(config: ChannelListConfig) -> bytes:
    main = config.coded_main_interval
    return bytes((config.low_frequency_factor, channel_bits(config.active_channels),
                  channel_bits(config.low_frequency_channels), config.coded_inter_pulse_interval,
                  main >> 8, main & 0xFF, config.channel_execution))


def init_channel_list_mode(number: int, config: ChannelListConfig) -> bytes:
    return encode_packet(number, Command.INIT_CHANNEL_LIST_MODE, init_channel_list_mode_data(config))


def start_channel_list_mode_data(pulses: tuple[ChannelPulse, ...]) -> bytes:
    data = bytearray()
    for pulse in pulses:
        data += bytes((pulse.mode, pulse.pulse_width_us >> 8, pulse.pulse_width_us & 0xFF, pulse.current_ma))
    return bytes(data)


def start_channel_list_mode(number: int, pulses: tuple[ChannelPulse, ...]) -> bytes:
    """One :class:`ChannelPulse` per active channel, in increasing channel order."""
    return encode_packet(number, Command.START_CHANNEL_LIST_MODE, start_channel_list_mode_data(pulses))


def stop_channel_list_mode(number: int) -> bytes:
    return encode_packet(number, Command.STOP_CHANNEL_LIST_MODE)


def single_pulse(number: int, channel: int, pulse: ChannelPulse) -> bytes:
    """SinglePulse: byte 7 is the channel 0..7 (channel 1 is 0)."""
    if channel not in CHANNELS:
        raise ValueError(f"channel must be 1..8, not {channel}")
    return encode_packet(number, Command.SINGLE_PULSE,
                         bytes((channel - 1, pulse.pulse_width_us >> 8, pulse.pulse_width_us & 0xFF,
                                pulse.current_ma)))


# --- RehaStim2 to PC (used by the emulator to answer, and by the tests) -----------------------------------


def init(number: int, version: int = PROTOCOL_VERSION) -> bytes:
    return encode_packet(number, Command.INIT, bytes((version,)))


def ack(number: int, command: Command, result: int = RESULT_OK, extra: bytes = b"") -> bytes:
    """An acknowledgement: the echoed packet number, the ack command, the signed result."""
    return encode_packet(number, command, bytes((unsigned(result),)) + extra)


def unknown_command(number: int, echoed_command: int) -> bytes:
    return encode_packet(number, Command.UNKNOWN_COMMAND, bytes((echoed_command,)))


def stimulation_error(number: int, code: int) -> bytes:
    return encode_packet(number, Command.STIMULATION_ERROR, bytes((unsigned(code),)))


def parse_start_channel_list_mode(data: bytes, active_channels: int) -> tuple[ChannelPulse, ...]:
    """The emulator's parse of StartChannelListMode; ``ValueError`` becomes a parameter error."""
    if len(data) != 4 * active_channels:
        raise ValueError(f"{len(data)} data bytes for {active_channels} active channel(s)")
    return tuple(ChannelPulse(pulse_width_us=(data[i + 1] << 8) | data[i + 2], current_ma=data[i + 3],
                              mode=data[i]) for i in range(0, len(data), 4))


def parse_init_channel_list_mode(data: bytes) -> ChannelListConfig:
    if len(data) != 7:
        raise ValueError(f"InitChannelListMode carries 7 data bytes, not {len(data)}")
    main_coded = (data[4] << 8) | data[5]
    return ChannelListConfig(active_channels=channels_of(data[1]), main_interval_ms=main_coded * 0.5 + 1.0,
                             inter_pulse_interval_ms=data[3] * 0.5 + 1.5,
                             low_frequency_channels=channels_of(data[2]), low_frequency_factor=data[0],
                             channel_execution=data[6])


def result_of(packet: Packet) -> int:
    """The signed result byte of an acknowledgement (a missing one is a transfer problem)."""
    if not packet.data:
        raise FramingError(f"acknowledgement {packet.command} carries no result byte")
    return signed(packet.data[0])
