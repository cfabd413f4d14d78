"""An emulated RehaStim2 that answers as the ScienceMode2 document (v1.24) says.

- Sends Init every InitRepetitionTime (500 ms) until it gets an InitAck (s. 4.1, 5.3).
- Answers every command with its acknowledgement: transfer error (-1) for a bad checksum or length,
  parameter error (-2) for values out of range or the wrong number of bytes, wrong mode error (-3) for a
  command the present mode does not take (Figure 4), UnknownCommand for a command number it does not know.
- Stops stimulation, resets its modes and starts sending Init again when no valid packet has come for
  WatchdogTimeout (1200 ms) (s. 5.2, "Data transfer physically broken").
- For tests: it can answer Busy, stay silent, send a StimulationError, or send raw bytes.

It keeps time with a :class:`~fesdash.devices.clock.Clock` and does its work in :meth:`service`, which the
caller runs in a loop (the command-line emulator) or step by step (tests on a virtual clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fesdash.devices.clock import Clock
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.sciencemode2 import commands as cmd
from fesdash.devices.sciencemode2.commands import Command, StimulationMode
from fesdash.devices.sciencemode2.framing import (
    STUFFING_BYTE,
    STUFFING_KEY,
    FrameReader,
    FramingError,
    Packet,
)

#: MOTOmed commands (section 3.4): there is no MOTOmed behind this emulator, so their acknowledgements carry
#: the MOTOmed connection error (-4).
_MOTOMED_COMMANDS = {50, 52, 54, 56, 70, 72, 74, 76, 80, 82, 84, 86, 12}


@dataclass
class EmulatorLog:
    """What the emulator did, for tests and the command line's messages."""

    events: list[str] = field(default_factory=list)
    received: list[Packet] = field(default_factory=list)   # the recent packets (bounded)
    counts: dict[int, int] = field(default_factory=dict)    # every packet received, by command
    bad_frames: int = 0

    def add(self, event: str) -> None:
        self.events.append(event)
        if len(self.events) > 1000:
            del self.events[:500]


class RehaStim2Emulator:
    def __init__(self, terminal: PseudoTerminal, clock: Clock, *, version: int = cmd.PROTOCOL_VERSION,
                 init_repetition_s: float = cmd.INIT_REPETITION_S,
                 watchdog_timeout_s: float = cmd.WATCHDOG_TIMEOUT_S) -> None:
        self.terminal = terminal
        self._clock = clock
        self.version = version
        self.init_repetition_s = init_repetition_s
        self.watchdog_timeout_s = watchdog_timeout_s
        self._reader = FrameReader()
        self._number = 0                 # the device's own packet counter (Init, StimulationError)
        self.log = EmulatorLog()
        # fault injection
        self.respond = True              # False: receive but never answer (no acknowledgement)
        self.busy_replies = 0            # answer this many stimulation commands with Busy (-8)
        self.forced_result: int | None = None  # answer the next stimulation command with this result
        self._reset()

    def _reset(self) -> None:
        self.connected = False
        self.mode = StimulationMode.START
        self.config: cmd.ChannelListConfig | None = None
        self.pulses: dict[int, cmd.ChannelPulse] = {}
        self._init_number: int | None = None
        self._next_init_at = self._clock.now()
        self._last_valid_at = self._clock.now()
        self.single_pulses = 0

    # --- what reaches the electrodes -------------------------------------------------------------------

    @property
    def stimulating(self) -> bool:
        return self.mode == StimulationMode.STARTED and any(p.current_ma and p.pulse_width_us
                                                           for p in self.pulses.values())

    def delivered(self, channel: int | None = None) -> cmd.ChannelPulse:
        """The pulse now generated on ``channel`` (default: the first active one); zero when stopped."""
        if self.mode != StimulationMode.STARTED or not self.pulses:
            return cmd.ChannelPulse(0, 0)
        key = channel if channel is not None else min(self.pulses)
        return self.pulses.get(key, cmd.ChannelPulse(0, 0))

    @property
    def frequency_hz(self) -> float:
        if self.config is None or self.config.main_interval_ms <= 1.0:
            return 0.0
        return 1000.0 / self.config.main_interval_ms

    # --- fault injection ---------------------------------------------------------------------------------

    def inject_stimulation_error(self, code: int) -> None:
        """As the device does on a kill switch, electrode or module problem: stop, back to start mode, tell
        the PC (StimulationError, command 38 of the overview table, with the device's packet counter)."""
        self._stop_stimulation(f"stimulation error {code}")
        self.mode = StimulationMode.START
        self._write(cmd.stimulation_error(self._own_number(), code))

    def send_raw(self, data: bytes) -> None:
        self._write(data)

    # --- the loop ------------------------------------------------------------------------------------------

    def service(self) -> None:
        now = self._clock.now()
        data = self.terminal.read()
        if data:
            for item in self._reader.feed(data):
                if isinstance(item, FramingError):
                    self._on_bad_frame(item)
                else:
                    self._on_packet(item, now)
        if self.connected and now - self._last_valid_at > self.watchdog_timeout_s + 1e-9:
            self._stop_stimulation("watchdog")
            self.log.add("watchdog expired: stimulation stopped, modes reset")
            self._reset()
            self._next_init_at = now
        if not self.connected and now >= self._next_init_at - 1e-9:
            self._init_number = self._own_number()
            self._write(cmd.init(self._init_number, self.version))
            self._next_init_at = now + self.init_repetition_s

    def _own_number(self) -> int:
        number = self._number
        self._number = (self._number + 1) % 256
        return number

    def _write(self, frame: bytes) -> None:
        self.terminal.write(frame)

    def _stop_stimulation(self, why: str) -> None:
        if self.stimulating:
            self.log.add(f"stimulation stopped ({why})")
        self.pulses = {}

    def _answer(self, frame: bytes) -> None:
        if self.respond:
            self._write(frame)

    def _on_bad_frame(self, error: FramingError) -> None:
        """Transfer error: the ack of the command with -1 if the command byte can be made out (s. 5.2)."""
        self.log.bad_frames += 1
        self.log.add(f"bad frame: {error}")
        frame = error.frame
        if not frame or not self.connected:
            return
        body = bytearray()
        escaped = False
        for byte in frame[5:-1]:
            if escaped:
                body.append(byte ^ STUFFING_KEY)
                escaped = False
            elif byte == STUFFING_BYTE:
                escaped = True
            else:
                body.append(byte)
        if len(body) >= 2 and body[1] in cmd.ACK_OF:
            self._answer(cmd.ack(body[0], cmd.ACK_OF[Command(body[1])], cmd.TRANSFER_ERROR))

    def _on_packet(self, packet: Packet, now: float) -> None:
        self.log.received.append(packet)
        self.log.counts[packet.command] = self.log.counts.get(packet.command, 0) + 1
        if len(self.log.received) > 2000:
            del self.log.received[:1000]
        command = packet.command
        if not self.connected:
            accepted = packet.number == self._init_number and packet.data[:1] == b"\x00"
            if command == Command.INIT_ACK and accepted:
                self.connected = True
                self._last_valid_at = now
                self.log.add("connected")
            elif command == Command.INIT_ACK:
                self.log.add(f"InitAck refused or for another Init: {packet}")
            return
        self._last_valid_at = now  # any packet without transfer error feeds the watchdog
        if command == Command.WATCHDOG:
            return
        if command == Command.INIT_ACK:
            return
        if command not in cmd.ACK_OF and command not in _MOTOMED_COMMANDS:
            self._answer(cmd.unknown_command(packet.number, command))
            return
        if command in _MOTOMED_COMMANDS:
            self._answer(cmd.ack(packet.number, command + 1, -4))
            return
        kind = Command(command)
        ack = cmd.ACK_OF[kind]
        busy_kinds = (Command.INIT_CHANNEL_LIST_MODE, Command.START_CHANNEL_LIST_MODE)
        if kind in busy_kinds and self.busy_replies > 0:
            self.busy_replies -= 1
            self._answer(cmd.ack(packet.number, ack, cmd.BUSY_ERROR))
            return
        if kind in busy_kinds and self.forced_result is not None:
            result, self.forced_result = self.forced_result, None
            self._answer(cmd.ack(packet.number, ack, result))
            return
        if kind == Command.GET_STIMULATION_MODE:
            self._answer(cmd.ack(packet.number, ack, cmd.RESULT_OK, bytes((int(self.mode),))))
        elif kind == Command.INIT_CHANNEL_LIST_MODE:
            self._answer(cmd.ack(packet.number, ack, self._init_channel_list(packet.data)))
        elif kind == Command.START_CHANNEL_LIST_MODE:
            self._answer(cmd.ack(packet.number, ack, self._start_channel_list(packet.data)))
        elif kind == Command.STOP_CHANNEL_LIST_MODE:
            self._stop_stimulation("StopChannelListMode")
            self.mode = StimulationMode.START
            self._answer(cmd.ack(packet.number, ack, cmd.RESULT_OK))
        elif kind == Command.SINGLE_PULSE:
            self._answer(cmd.ack(packet.number, ack, self._single_pulse(packet.data)))

    def _init_channel_list(self, data: bytes) -> int:
        if self.mode == StimulationMode.STARTED:
            return cmd.WRONG_MODE_ERROR
        try:
            config = cmd.parse_init_channel_list_mode(data)
        except ValueError as exc:
            self.log.add(f"InitChannelListMode parameter error: {exc}")
            return cmd.PARAMETER_ERROR
        # "in the current software version the minimum ... interval is 8 ms"; 1 ms codes one-shot mode
        if (config.main_interval_ms != 1.0 and config.main_interval_ms < cmd.MIN_INTERVAL_MS) or \
                config.inter_pulse_interval_ms < cmd.MIN_INTERVAL_MS:
            self.log.add("InitChannelListMode parameter error: interval below 8 ms")
            return cmd.PARAMETER_ERROR
        self.config = config
        self.mode = StimulationMode.INITIALIZED
        self.pulses = {}
        return cmd.RESULT_OK

    def _start_channel_list(self, data: bytes) -> int:
        if self.mode not in (StimulationMode.INITIALIZED, StimulationMode.STARTED) or self.config is None:
            return cmd.WRONG_MODE_ERROR
        try:
            pulses = cmd.parse_start_channel_list_mode(data, len(self.config.active_channels))
        except ValueError as exc:
            self.log.add(f"StartChannelListMode parameter error: {exc}")
            return cmd.PARAMETER_ERROR
        self.pulses = dict(zip(sorted(self.config.active_channels), pulses, strict=True))
        self.mode = StimulationMode.STARTED
        return cmd.RESULT_OK

    def _single_pulse(self, data: bytes) -> int:
        if self.mode != StimulationMode.START:
            return cmd.WRONG_MODE_ERROR
        if len(data) != 4 or data[0] > 7:
            return cmd.PARAMETER_ERROR
        try:
            cmd.ChannelPulse(pulse_width_us=(data[1] << 8) | data[2], current_ma=data[3])
        except ValueError:
            return cmd.PARAMETER_ERROR
        self.single_pulses += 1
        return cmd.RESULT_OK

    def time_to_next_event(self) -> float:
        """Seconds until the emulator has something to do unasked (Init, watchdog)."""
        now = self._clock.now()
        if self.connected:
            return max(0.0, self._last_valid_at + self.watchdog_timeout_s - now)
        return max(0.0, self._next_init_at - now) if math.isfinite(self._next_init_at) else 1.0
