"""The emulators answer as the ScienceMode2 document and docs/hardware.md say, talked to byte by byte
through a pyserial port on the pty (not through our drivers), and the participant coupling turns delivered
stimulation into the force the emulated sensor streams."""

from __future__ import annotations

import select
import subprocess
import sys

import pytest
import serial

from fesdash.devices.clock import ManualClock
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.emulators.rehastim2 import RehaStim2Emulator
from fesdash.devices.emulators.station import EmulatedDevices
from fesdash.devices.participants import load_participant
from fesdash.devices.sciencemode2 import commands as c
from fesdash.devices.sciencemode2.commands import Command, StimulationMode
from fesdash.devices.sciencemode2.framing import FrameReader, Packet, encode_packet

pytestmark = pytest.mark.hardware


class Wire:
    """The PC side, by hand."""

    def __init__(self) -> None:
        self.clock = ManualClock()
        self.pty = PseudoTerminal()
        self.emu = RehaStim2Emulator(self.pty, self.clock)
        self.port = serial.Serial(self.pty.path, 460800, timeout=0)
        self.reader = FrameReader()

    def receive(self) -> list:
        self.emu.service()
        select.select([self.port.fileno()], [], [], 0.01)
        return self.reader.feed(self.port.read(4096))

    def send(self, frame: bytes) -> list:
        self.port.write(frame)
        self.pty.wait_readable(0.05)
        return self.receive()

    def connect(self) -> None:
        (init,) = self.receive()
        assert init.command == Command.INIT and init.data == bytes((c.PROTOCOL_VERSION,))
        assert self.send(c.init_ack(init.number)) == []
        assert self.emu.connected

    def close(self) -> None:
        self.port.close()
        self.pty.close()


@pytest.fixture
def wire():
    w = Wire()
    yield w
    w.close()


def ack_result(items: list, command: Command) -> int:
    (packet,) = items
    assert isinstance(packet, Packet) and packet.command == command
    return c.signed(packet.data[0])


def test_init_every_500_ms_until_acknowledged(wire):
    first = wire.receive()
    assert [p.command for p in first] == [Command.INIT]
    wire.clock.advance(0.49)
    assert wire.receive() == []
    wire.clock.advance(0.02)
    (again,) = wire.receive()
    assert again.command == Command.INIT and again.number == (first[0].number + 1) % 256
    # an InitAck for the older Init does not count
    wire.send(c.init_ack(first[0].number))
    assert not wire.emu.connected
    wire.send(c.init_ack(again.number))
    assert wire.emu.connected


def test_channel_list_mode_sequence_and_mode_answers(wire):
    wire.connect()
    config = c.ChannelListConfig(active_channels=(1, 3), main_interval_ms=40.0)
    assert ack_result(wire.send(c.start_channel_list_mode(1, (c.ChannelPulse(200, 20),) * 2)),
                      Command.START_CHANNEL_LIST_MODE_ACK) == c.WRONG_MODE_ERROR  # not initialised yet
    assert ack_result(wire.send(c.init_channel_list_mode(2, config)), Command.INIT_CHANNEL_LIST_MODE_ACK) == 0
    (mode,) = wire.send(c.get_stimulation_mode(3))
    assert mode.data == bytes((0, StimulationMode.INITIALIZED))
    pulses = (c.ChannelPulse(200, 20), c.ChannelPulse(300, 15))
    answer = wire.send(c.start_channel_list_mode(4, pulses))
    assert ack_result(answer, Command.START_CHANNEL_LIST_MODE_ACK) == 0
    assert wire.emu.delivered(3) == c.ChannelPulse(300, 15) and wire.emu.frequency_hz == 25.0
    assert ack_result(wire.send(c.init_channel_list_mode(5, config)),
                      Command.INIT_CHANNEL_LIST_MODE_ACK) == c.WRONG_MODE_ERROR  # while stimulating
    assert ack_result(wire.send(c.single_pulse(6, 1, c.ChannelPulse(100, 10))),
                      Command.SINGLE_PULSE_ACK) == c.WRONG_MODE_ERROR
    assert ack_result(wire.send(c.stop_channel_list_mode(7)), Command.STOP_CHANNEL_LIST_MODE_ACK) == 0
    assert not wire.emu.stimulating and wire.emu.mode == StimulationMode.START
    assert ack_result(wire.send(c.single_pulse(8, 1, c.ChannelPulse(100, 10))), Command.SINGLE_PULSE_ACK) == 0


def test_parameter_errors(wire):
    wire.connect()
    config = c.ChannelListConfig(active_channels=(1,), main_interval_ms=40.0)
    wire.send(c.init_channel_list_mode(1, config))
    # two channels' worth of bytes for one active channel
    data = c.start_channel_list_mode_data((c.ChannelPulse(200, 20),) * 2)
    assert ack_result(wire.send(encode_packet(2, Command.START_CHANNEL_LIST_MODE, data)),
                      Command.START_CHANNEL_LIST_MODE_ACK) == c.PARAMETER_ERROR
    # pulse width 501 us (0x01F5) and current 131 mA are out of range
    for raw in (bytes((0, 0x01, 0xF5, 20)), bytes((0, 0x00, 0xC8, 131)), bytes((3, 0x00, 0xC8, 20))):
        assert ack_result(wire.send(encode_packet(3, Command.START_CHANNEL_LIST_MODE, raw)),
                          Command.START_CHANNEL_LIST_MODE_ACK) == c.PARAMETER_ERROR
    # a main interval of 5 ms (coded 8) is below the 8 ms minimum
    raw = bytes((0, 0x01, 0x00, 13, 0, 8, 0))
    wire.send(c.stop_channel_list_mode(4))
    assert ack_result(wire.send(encode_packet(5, Command.INIT_CHANNEL_LIST_MODE, raw)),
                      Command.INIT_CHANNEL_LIST_MODE_ACK) == c.PARAMETER_ERROR
    assert not wire.emu.stimulating


def test_transfer_error_on_bad_checksum(wire):
    wire.connect()
    frame = bytearray(c.init_channel_list_mode(9, c.ChannelListConfig((1,), 40.0)))
    frame[2] ^= 0x10
    items = wire.send(bytes(frame))
    assert ack_result(items, Command.INIT_CHANNEL_LIST_MODE_ACK) == c.TRANSFER_ERROR
    assert items[0].number == 9 and wire.emu.log.bad_frames == 1


def test_unknown_command_is_echoed(wire):
    wire.connect()
    (packet,) = wire.send(encode_packet(11, 99))
    assert packet == Packet(11, Command.UNKNOWN_COMMAND, bytes((99,)))


def test_own_watchdog_1200_ms(wire):
    wire.connect()
    wire.send(c.init_channel_list_mode(1, c.ChannelListConfig((1,), 40.0)))
    wire.send(c.start_channel_list_mode(2, (c.ChannelPulse(300, 20),)))
    for _ in range(3):  # a Watchdog every second keeps it going
        wire.clock.advance(1.0)
        wire.send(c.watchdog(3))
    assert wire.emu.stimulating
    wire.clock.advance(1.2)
    wire.receive()
    assert wire.emu.stimulating  # exactly 1200 ms: not yet
    wire.clock.advance(0.001)
    items = wire.receive()
    assert not wire.emu.stimulating and not wire.emu.connected and wire.emu.mode == StimulationMode.START
    assert [p.command for p in items] == [Command.INIT]  # and it asks for a new connection


def test_bad_frames_do_not_feed_the_watchdog(wire):
    wire.connect()
    wire.send(c.init_channel_list_mode(1, c.ChannelListConfig((1,), 40.0)))
    wire.send(c.start_channel_list_mode(2, (c.ChannelPulse(300, 20),)))
    bad = bytearray(c.watchdog(3))
    bad[2] ^= 1
    for _ in range(13):
        wire.clock.advance(0.1)
        wire.send(bytes(bad))
    assert not wire.emu.stimulating


def test_coupling_turns_pulses_into_force():
    clock = ManualClock()
    # the paper participant without noise, so the settled force can be compared with the IRC itself
    spec = load_participant({"irc": {"kind": "polynomial", "coefficients": [-18.3, 2.199, -0.08703, 0.001403,
                                                                            -7.185e-6]},
                             "lad": {"b0": 1.5, "a1": 2.0, "a0": 1.5}, "tau": 0.1, "tolerated_max": 90})
    devices = EmulatedDevices(spec, clock)
    try:
        devices.stimulator.connected = True
        devices.stimulator.mode = StimulationMode.STARTED
        devices.stimulator.config = c.ChannelListConfig((1,), 40.0)
        devices.stimulator.pulses = {1: c.ChannelPulse(300, 20)}  # 300 us x 20 mA = 60 % of 500 us x 20 mA
        devices.stimulator._last_valid_at = 1e9  # keep its watchdog quiet in this test
        port = serial.Serial(devices.sensor_pty.path, 115200, timeout=0)
        lines = b""
        for _ in range(1200):  # 12 s: the LAD (poles -1 +- 0.71j) settles to e^-12
            clock.advance(0.01)
            devices.service()
            lines += port.read(65536)
        port.close()
        assert devices.coupling.intensity == pytest.approx(60.0)
        last = lines.strip().split(b"\n")[-1].split()
        assert last[0] == b"S"
        fx, fy, fz = (float(v) for v in last[3:6])
        resultant = (fx * fx + fy * fy + fz * fz) ** 0.5
        # independent reference: the paper participant's IRC at u = 60 (MATH.md s. 1 coefficients), in N
        coefficients = (-18.3, 2.199, -0.08703, 0.001403, -7.185e-6)
        static = sum(ck * 60.0 ** k for k, ck in enumerate(coefficients))
        assert resultant == pytest.approx(static, rel=1e-3)  # 10.26 N
        assert len(lines.strip().split(b"\n")) == pytest.approx(1200, abs=2)
    finally:
        devices.close()


def test_command_line_prints_the_ports():
    out = subprocess.run([sys.executable, "-m", "fesdash.devices.emulators", "--duration", "0.3",
                          "--no-realtime"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert "fesdash serve --stimulator sciencemode2:/dev/pts/" in out.stdout
    assert "--sensor line:/dev/pts/" in out.stdout and "scheduling: default scheduling" in out.stdout
