"""The RehaStim2 as a :class:`~fesdash.devices.base.Stimulator`, over ScienceMode2 (document v1.24).

Serial settings: 460800 baud, 8 data bits, even parity, 1 stop bit, no flow control (Table 4).

The sequence: the device sends Init every 500 ms; we answer InitAck, then InitChannelListMode for the one
configured channel at the session's frequency; the first StartChannelListMode starts the channel list, every
later one updates it. Everything after ``open`` runs on the control tick and never waits for the device:

- **One command in flight.** A command goes out only once the previous one is acknowledged. The newest
  intensity waits in ``_desired`` and is sent when the device can take it, at most once per stimulation
  period (faster updates would be skipped by the device anyway, s. 1.3). ``stop()`` is the exception to
  the period, never to the acknowledgement rule: zero goes out as soon as no command is in flight.
- **MaxResponseTime.** An acknowledgement later than 100 ms (Table 7) is a fault.
- **Busy** (-8) means "wait for the response" (s. 5.1): the newest command is sent again on a later tick;
  a device that stays busy for longer than the response time is a fault.
- **Watchdog.** ``keep_alive()`` sends the Watchdog command when nothing else has gone out for a while,
  well inside the device's 1200 ms WatchdogTimeout. It is sent from the tick only: a frozen loop sends
  nothing, and the device stops by itself (DESIGN.md s. 3).
- **Faults** (a refused command, a stimulation error from the device, garbage on the line, the port gone,
  a missing acknowledgement, the device restarting the connection) latch: ``poll_error`` returns the reason,
  stimulation is stopped with StopChannelListMode where the line still works, and the watchdog is no longer
  fed, so the device's own watchdog stops it too if our stop does not arrive. Only a new ``open`` clears it.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import serial

from fesdash.devices.base import DeviceError
from fesdash.devices.clock import Clock, MonotonicClock
from fesdash.devices.sciencemode2 import commands as cmd
from fesdash.devices.sciencemode2.commands import Command
from fesdash.devices.sciencemode2.framing import FrameReader, FramingError, Packet
from fesdash.devices.sciencemode2.settings import StimulationSettings
from fesdash.devices.serial_port import close_port, open_serial, read_available, write_all

BAUDRATE = 460800
NAME = "RehaStim2"
#: After a Busy answer, wait this long before sending again (the device is finishing the last command).
BUSY_RETRY_S = 0.005

#: MOTOmed information packets the device may send unasked; they do not concern the stimulator.
_IGNORED_INFORMATION = {58, 60, 89, 90}

_COMMAND_NAMES = {
    Command.INIT_CHANNEL_LIST_MODE: "InitChannelListMode",
    Command.START_CHANNEL_LIST_MODE: "StartChannelListMode",
    Command.STOP_CHANNEL_LIST_MODE: "StopChannelListMode",
    Command.GET_STIMULATION_MODE: "GetStimulationMode",
    Command.SINGLE_PULSE: "SinglePulse",
}


@dataclass(slots=True)
class _InFlight:
    command: Command
    number: int
    sent_at: float
    pulse: cmd.ChannelPulse | None = None


class RehaStim2Stimulator:
    """ScienceMode2 driver. ``clock`` times the protocol (real devices: :class:`MonotonicClock`)."""

    kind = "sciencemode2"
    is_virtual = False

    def __init__(self, port_url: str, settings: StimulationSettings | None = None, clock: Clock | None = None,
                 *, connect_timeout_s: float = 1.6, watchdog_interval_s: float = 0.3,
                 accepted_versions: frozenset[int] | None = None) -> None:
        self.port_url = port_url
        self.settings = settings or StimulationSettings()
        self.unit = self.settings.unit
        self.intensity_range = self.settings.intensity_range
        self._clock = clock or MonotonicClock()
        self._connect_timeout_s = connect_timeout_s
        self._watchdog_interval_s = watchdog_interval_s
        self._accepted_versions = accepted_versions
        self._port: serial.SerialBase | None = None
        self._closing = False
        self._reset_state()

    def _reset_state(self) -> None:
        self._state = "closed"           # closed, connecting, initializing, ready, fault
        self._reader = FrameReader()
        self._number = 0
        self._in_flight: _InFlight | None = None
        self._zero = self.settings.pulse(0.0)
        self._desired = self._zero
        self._applied: cmd.ChannelPulse | None = None   # last acknowledged StartChannelListMode
        self._last_update_at = -math.inf
        self._last_tx_at = -math.inf
        self._busy_since: float | None = None
        self._force_next = False
        self._retry_at = -math.inf
        self._error: str | None = None
        self._stop_sent_after_fault = False
        self.device_version: int | None = None

    # --- the Stimulator protocol ------------------------------------------------------------------------

    @property
    def state(self) -> str:
        return self._state

    @property
    def applied_intensity(self) -> float:
        """What the device has acknowledged, in device units (0 before the first acknowledgement)."""
        pulse = self._applied
        if pulse is None or pulse.current_ma == 0:
            return 0.0
        return float(pulse.pulse_width_us if self.settings.control == "pulse_width" else pulse.current_ma)

    def open(self, wait: bool = True) -> None:
        """Open the port and start the Init handshake. With ``wait`` (the default), block up to
        ``connect_timeout_s`` of real time until the channel list is initialised and raise
        :class:`DeviceError` if it is not; without, the handshake continues on the ticks."""
        self.close()
        self._reset_state()
        self._port = open_serial(self.port_url, baudrate=BAUDRATE, parity=serial.PARITY_EVEN,
                                 bytesize=serial.EIGHTBITS, stopbits=serial.STOPBITS_ONE, what=NAME)
        with contextlib.suppress(serial.SerialException, OSError):
            self._port.reset_input_buffer()  # stale Init packets from before we listened
        self._state = "connecting"
        self._connect_started = self._clock.now()
        if not wait:
            return
        deadline = time.perf_counter() + self._connect_timeout_s
        while self._state in ("connecting", "initializing") and time.perf_counter() < deadline:
            self._service()
            time.sleep(0.002)
        if self._state == "fault":
            raise DeviceError(self._error or f"{NAME}: connection failed")
        if self._state != "ready":
            reason = self._no_init_reason() if self._state == "connecting" else \
                f"{NAME}: no answer to InitChannelListMode"
            self._fail(reason)
            raise DeviceError(reason)

    def write(self, intensity: float) -> None:
        if not math.isfinite(intensity):
            self._desired = self._zero
            self._fail(f"{NAME}: the intensity to send was not a number ({intensity}); stimulation stopped")
            return
        self._desired = self.settings.pulse(intensity)
        self._service()

    def keep_alive(self) -> None:
        self._service()
        if self._state in ("initializing", "ready") and self._in_flight is None and \
                self._clock.now() - self._last_tx_at >= self._watchdog_interval_s:
            self._send(cmd.watchdog(self._next_number()))

    def stop(self) -> None:
        self._desired = self._zero
        if self._state == "fault":
            self._stop_after_fault()
            return
        self._force_next = True
        self._service()

    def poll_error(self) -> str | None:
        """The latched fault, or, while the handshake is still going on, a (not latched) sentence saying so:
        a station refuses to start a procedure on a device that is not ready."""
        self._service()
        if self._error is None and self._state in ("connecting", "initializing"):
            return f"{NAME}: still connecting (waiting for the device's Init and the channel list set-up)"
        return self._error

    def close(self) -> None:
        """StopChannelListMode, then close the port. This may wait (real time) for the acknowledgement of a
        command in flight, at most the protocol's 100 ms, so that the stop is not dropped: it runs when a
        session closes, not on a tick."""
        if self._port is None:
            return
        self._closing = True
        try:
            if self._state in ("initializing", "ready"):
                deadline = time.perf_counter() + cmd.MAX_RESPONSE_S
                while self._in_flight is not None and self._port is not None and \
                        time.perf_counter() < deadline:
                    self._service()
                    time.sleep(0.001)
                if self._port is not None:
                    # no flush (tcdrain): it could wait for ever on a device that stopped reading; the
                    # kernel sends what was written
                    write_all(self._port, cmd.stop_channel_list_mode(self._next_number()), NAME)
        except (DeviceError, serial.SerialException, OSError, TypeError, AttributeError):
            pass
        finally:
            port, self._port = self._port, None
            close_port(port)
            self._state = "closed"
            self._closing = False

    # --- the machinery ----------------------------------------------------------------------------------

    def _next_number(self) -> int:
        number = self._number
        self._number = (self._number + 1) % 256
        return number

    def _send(self, frame: bytes, in_flight: _InFlight | None = None) -> None:
        if self._port is None:
            return
        try:
            write_all(self._port, frame, NAME)
        except DeviceError as exc:
            self._fail(str(exc))
            return
        now = self._clock.now()
        self._last_tx_at = now
        if in_flight is not None:
            in_flight.sent_at = now
            self._in_flight = in_flight

    def _send_command(self, command: Command, pulse: cmd.ChannelPulse | None = None) -> None:
        number = self._next_number()
        if command == Command.START_CHANNEL_LIST_MODE:
            assert pulse is not None
            frame = cmd.start_channel_list_mode(number, (pulse,))
            self._last_update_at = self._clock.now()
        elif command == Command.INIT_CHANNEL_LIST_MODE:
            frame = cmd.init_channel_list_mode(number, self.settings.channel_list())
        else:
            frame = cmd.stop_channel_list_mode(number)
        self._send(frame, _InFlight(command, number, 0.0, pulse))

    def _timed_out(self) -> bool:
        flight = self._in_flight
        return flight is not None and self._clock.now() - flight.sent_at > cmd.MAX_RESPONSE_S

    def _no_init_reason(self) -> str:
        return (f"{NAME}: no Init from the device on {self.port_url} within {self._connect_timeout_s:.1f} s: "
                "is it switched on, connected, and in ScienceMode2 (start screen)?")

    def _service(self) -> None:
        if self._port is None or self._state in ("closed",):
            return
        try:
            data = read_available(self._port, NAME)
        except DeviceError as exc:
            self._fail(str(exc))
            self._close_port_quietly()
            return
        if data:
            for item in self._reader.feed(data):
                if isinstance(item, FramingError):
                    self._fail(f"{NAME}: garbage on the serial line ({item}); stimulation stopped")
                elif self._state != "fault":
                    self._handle(item)
        if self._state == "fault":
            self._stop_after_fault()
            return
        now = self._clock.now()
        if self._in_flight is not None and self._timed_out():
            name = _COMMAND_NAMES.get(self._in_flight.command, str(self._in_flight.command))
            self._fail(f"{NAME}: no acknowledgement of {name} within {cmd.MAX_RESPONSE_S * 1000:.0f} ms "
                       "(the protocol's MaxResponseTime); stimulation stopped")
            self._stop_after_fault()
            return
        if self._state == "connecting" and now - self._connect_started > 2 * self._connect_timeout_s:
            self._fail(self._no_init_reason())
            return
        if self._state == "ready":
            self._flush(now)

    def _flush(self, now: float) -> None:
        if self._in_flight is not None or now < self._retry_at or self._closing:
            return
        if self._applied == self._desired and not self._force_next:
            return
        if self._applied is None and self._desired == self._zero and not self._force_next:
            return  # nothing started, nothing to zero
        if not self._force_next and now - self._last_update_at < self.settings.period_s - 1e-9:
            return
        self._force_next = False
        self._send_command(Command.START_CHANNEL_LIST_MODE, self._desired)

    def _handle(self, packet: Packet) -> None:
        command = packet.command
        if command == Command.INIT:
            self._handle_init(packet)
        elif command == Command.STIMULATION_ERROR:
            code = cmd.signed(packet.data[0]) if packet.data else 0
            self._fail(f"{NAME} stopped stimulation: {cmd.stimulation_error_meaning(code)}")
        elif command == Command.UNKNOWN_COMMAND:
            echoed = packet.data[0] if packet.data else -1
            self._fail(f"{NAME} does not know command {echoed} (protocol mismatch)")
        elif command in cmd.ACK_OF.values():
            self._handle_ack(packet)
        elif command in _IGNORED_INFORMATION:
            return
        else:
            self._fail(f"{NAME} sent command {command}, which a stimulator session does not expect")

    def _handle_init(self, packet: Packet) -> None:
        if self._state in ("ready",) or (self._state == "initializing" and self._applied is not None):
            self._fail(f"{NAME} restarted the connection (its watchdog expired, it was reset, or "
                       "ScienceMode2 was left); stimulation has stopped")
            return
        # Connecting, or our InitAck was lost and the device repeats Init (s. 5.3): answer again.
        version = packet.data[0] if packet.data else None
        self.device_version = version
        if self._accepted_versions is not None and version not in self._accepted_versions:
            self._send(cmd.init_ack(packet.number, cmd.INCOMPATIBLE_VERSION))
            self._fail(f"{NAME} speaks protocol version {version}, which this driver does not accept")
            return
        self._send(cmd.init_ack(packet.number, cmd.RESULT_OK))
        self._in_flight = None
        self._state = "initializing"
        self._send_command(Command.INIT_CHANNEL_LIST_MODE)

    def _handle_ack(self, packet: Packet) -> None:
        flight = self._in_flight
        try:
            result = cmd.result_of(packet)
        except FramingError as exc:
            self._fail(f"{NAME}: malformed acknowledgement ({exc})")
            return
        matches = flight is not None and packet.command == cmd.ACK_OF[flight.command] and \
            packet.number == flight.number
        if not matches:
            if packet.command == Command.START_CHANNEL_LIST_MODE_ACK and result in cmd.STIMULATION_ERRORS \
                    and (flight is None or flight.command != Command.START_CHANNEL_LIST_MODE):
                # The document's detail table gives StimulationError the command StartChannelListModeAck;
                # an unsolicited one with an error code is read as a stimulation error.
                self._fail(f"{NAME} stopped stimulation: {cmd.stimulation_error_meaning(result)}")
                return
            expected = "nothing" if flight is None else f"the answer to packet {flight.number}"
            self._fail(f"{NAME} sent acknowledgement {packet.command} for packet {packet.number} while we "
                       f"waited for {expected} (protocol out of step)")
            return
        assert flight is not None
        self._in_flight = None
        now = self._clock.now()
        name = _COMMAND_NAMES.get(flight.command, str(flight.command))
        if result == cmd.BUSY_ERROR:
            self._busy_since = self._busy_since if self._busy_since is not None else flight.sent_at
            if now - self._busy_since > cmd.MAX_RESPONSE_S:
                self._fail(f"{NAME} stayed busy for more than {cmd.MAX_RESPONSE_S * 1000:.0f} ms; "
                           "stimulation stopped")
            elif flight.command == Command.INIT_CHANNEL_LIST_MODE:
                self._send_command(Command.INIT_CHANNEL_LIST_MODE)
            else:
                self._force_next = self._force_next or flight.command == Command.STOP_CHANNEL_LIST_MODE
                self._last_update_at = -math.inf  # the newest value goes out on a later tick
                self._retry_at = now + BUSY_RETRY_S
            return
        self._busy_since = None
        if result != cmd.RESULT_OK:
            self._fail(f"{NAME} refused {name}: {cmd.result_meaning(result)}")
            return
        if flight.command == Command.INIT_CHANNEL_LIST_MODE:
            self._state = "ready"
        elif flight.command == Command.START_CHANNEL_LIST_MODE:
            self._applied = flight.pulse

    def _fail(self, reason: str) -> None:
        if self._error is None:
            self._error = reason
        if self._state != "closed":
            self._state = "fault"

    def _stop_after_fault(self) -> None:
        """Once per fault, tell the device to stop, if the line works and no answer is pending."""
        if self._stop_sent_after_fault or self._port is None:
            return
        if self._in_flight is not None and not self._timed_out():
            return  # the acknowledgement may still come; the next tick tries again
        self._stop_sent_after_fault = True
        self._in_flight = None
        try:
            write_all(self._port, cmd.stop_channel_list_mode(self._next_number()), NAME)
        except DeviceError:
            self._close_port_quietly()

    def _close_port_quietly(self) -> None:
        port, self._port = self._port, None
        close_port(port)
