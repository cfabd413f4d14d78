"""The ScienceMode2 driver against the emulated RehaStim2 over a real pseudo-terminal (os.openpty).

Driver and emulator share a ManualClock, so protocol times (100 ms MaxResponseTime, 1200 ms watchdog, the
40 ms stimulation period) are virtual and exact; only the bytes travel in real time through the pty.
"""

from __future__ import annotations

import select

import pytest

from fesdash.devices.base import DeviceError, Stimulator
from fesdash.devices.clock import ManualClock
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.emulators.rehastim2 import RehaStim2Emulator
from fesdash.devices.sciencemode2.commands import Command, StimulationMode
from fesdash.devices.sciencemode2.driver import RehaStim2Stimulator
from fesdash.devices.sciencemode2.settings import StimulationSettings

pytestmark = pytest.mark.hardware

TICK_S = 0.01


class Rig:
    def __init__(self, settings: StimulationSettings | None = None, **driver_kw) -> None:
        self.clock = ManualClock(100.0)
        self.pty = PseudoTerminal()
        self.emu = RehaStim2Emulator(self.pty, self.clock)
        self.drv = RehaStim2Stimulator(self.pty.path, settings, self.clock, **driver_kw)

    def pump(self) -> None:
        """Let bytes cross until both sides are quiet (bounded; waits for an answer that is due)."""
        for _ in range(50):
            self.emu.service()
            port = self.drv._port
            if port is not None and not self.pty.closed:
                select.select([port.fileno()], [], [], 0.0005)
            before = self.drv._in_flight
            self.drv.poll_error()
            if self.drv._in_flight is None and before is None:
                if not self.pty.wait_readable(0.0005):
                    break
            elif self.drv._in_flight is not None and self.emu.respond:
                self.pty.wait_readable(0.02)

    def connect(self) -> None:
        self.drv.open(wait=False)
        self.pump()
        assert self.drv.state == "ready", self.drv.poll_error()

    def tick(self, intensity: float | None = None, keep_alive: bool = True) -> None:
        """One control tick: advance time, write, keep alive, let the bytes cross."""
        self.clock.advance(TICK_S)
        if intensity is not None:
            self.drv.write(intensity)
        if keep_alive:
            self.drv.keep_alive()
        self.pump()

    def until_received(self, command: Command) -> None:
        """Service the emulator until it has received ``command`` (bounded), e.g. after the driver closed."""
        for _ in range(50):
            self.pty.wait_readable(0.002)
            self.emu.service()
            if self.emu.log.counts.get(command):
                return

    def starts(self) -> list:
        return [p for p in self.emu.log.received if p.command == Command.START_CHANNEL_LIST_MODE]

    def close(self) -> None:
        self.drv.close()
        self.pty.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_is_a_stimulator_with_device_units(rig):
    assert isinstance(rig.drv, Stimulator)
    assert rig.drv.unit == "us" and rig.drv.intensity_range == (0.0, 500.0)
    assert rig.drv.kind == "sciencemode2" and rig.drv.is_virtual is False


def test_handshake_initialises_the_channel_list(rig):
    rig.connect()
    assert rig.emu.connected and rig.emu.mode == StimulationMode.INITIALIZED
    assert rig.emu.config.active_channels == (1,)
    assert rig.emu.config.main_interval_ms == 40.0  # 25 Hz
    assert rig.drv.device_version == 1


def test_write_reaches_the_electrodes(rig):
    rig.connect()
    rig.tick(200)
    assert rig.emu.mode == StimulationMode.STARTED
    assert rig.emu.delivered() == type(rig.emu.delivered())(200, 20, 0)
    assert rig.drv.applied_intensity == 200
    assert rig.drv.poll_error() is None


def test_one_update_per_stimulation_period_and_the_newest_wins(rig):
    rig.connect()
    rig.tick(100)  # first update at once
    for value in (110, 120, 130):  # three ticks of 10 ms: inside the 40 ms period
        rig.tick(value)
    assert [p.data[2] for p in rig.starts()] == [100]
    rig.tick(140)  # 40 ms after the first update: the newest value goes out
    assert len(rig.starts()) == 2 and rig.emu.delivered().pulse_width_us == 140
    # over 1 s of ticks with a new value every tick, at most 1 s / 40 ms + 1 updates
    for k in range(100):
        rig.tick(150 + k)
    assert len(rig.starts()) - 2 <= 26
    assert rig.emu.delivered().pulse_width_us >= 245  # it keeps up with the newest


def test_never_sends_before_the_acknowledgement_and_100_ms_timeout_is_a_fault(rig):
    rig.connect()
    rig.tick(100)
    rig.emu.respond = False
    sent_before = len(rig.starts())
    sent_at = error_at = None
    for value in range(150, 180):  # new values every tick, none acknowledged
        rig.tick(value)
        if sent_at is None and rig.drv._in_flight is not None:
            sent_at = rig.drv._in_flight.sent_at
        if rig.drv.poll_error():
            error_at = rig.clock.now()
            break
    assert len(rig.starts()) == sent_before + 1  # the one in flight, nothing after it
    error = rig.drv.poll_error()
    assert error is not None and "within 100 ms" in error and "StartChannelListMode" in error
    assert 0.1 < error_at - sent_at <= 0.1 + TICK_S + 1e-9  # on the first tick after the 100 ms
    assert rig.drv.state == "fault"
    # the fault tried to stop the device, and no watchdog feeds it any more
    assert rig.emu.log.received[-1].command == Command.STOP_CHANNEL_LIST_MODE
    for _ in range(50):
        rig.tick(0)
    assert rig.emu.log.received[-1].command == Command.STOP_CHANNEL_LIST_MODE


def test_timeout_is_not_raised_early(rig):
    rig.connect()
    rig.emu.respond = False
    rig.tick(100)
    for _ in range(9):  # 90 ms later: still waiting, no fault
        rig.tick(120)
    assert rig.drv.poll_error() is None


def test_busy_is_retried_with_the_newest_value(rig):
    rig.connect()
    rig.emu.busy_replies = 2
    rig.tick(100)
    rig.tick(180)
    rig.tick(180)
    assert rig.drv.poll_error() is None
    assert rig.emu.delivered().pulse_width_us == 180


def test_busy_for_longer_than_the_response_time_is_a_fault(rig):
    rig.connect()
    rig.emu.busy_replies = 1000
    for _ in range(15):
        rig.tick(100)
    assert "busy" in (rig.drv.poll_error() or "")


def test_stop_goes_out_before_the_period_is_over(rig):
    rig.connect()
    rig.tick(300)
    rig.clock.advance(0.001)
    rig.drv.stop()
    rig.pump()
    assert rig.emu.delivered().current_ma == 0 and rig.emu.delivered().pulse_width_us == 0
    assert not rig.emu.stimulating


def test_zero_means_no_current_and_no_pulse_width(rig):
    rig.connect()
    rig.tick(300)
    for _ in range(5):
        rig.tick(0.3)  # rounds to 0 us
    assert rig.emu.delivered() == type(rig.emu.delivered())(0, 0, 0)


def test_watchdog_keeps_the_device_alive_from_the_tick(rig):
    rig.connect()
    rig.tick(250)
    for _ in range(300):  # 3 s of ticks without a new value
        rig.tick(None)
    assert rig.emu.connected and rig.emu.stimulating
    watchdogs = [p for p in rig.emu.log.received if p.command == Command.WATCHDOG]
    assert 8 <= len(watchdogs) <= 12  # one per 0.3 s


def test_frozen_loop_stops_the_device_by_its_own_watchdog_after_1200_ms(rig):
    rig.connect()
    rig.tick(250)
    frozen_at = rig.clock.now()
    for _ in range(119):  # the loop hangs: nothing from the PC; 1.19 s later it still stimulates
        rig.clock.advance(TICK_S)
        rig.emu.service()
    assert rig.emu.stimulating
    rig.clock.advance(0.02)  # 1.21 s
    rig.emu.service()
    assert not rig.emu.stimulating and rig.emu.mode == StimulationMode.START and not rig.emu.connected
    assert any("watchdog" in e for e in rig.emu.log.events)
    assert rig.clock.now() - frozen_at == pytest.approx(1.21)
    # when the loop wakes up, the driver learns the device restarted the connection: a fault, no restart
    rig.tick(250)
    error = rig.drv.poll_error()
    assert error is not None and "restarted the connection" in error
    assert not rig.emu.stimulating


@pytest.mark.parametrize(("code", "words"), [(-1, "emergency switch"), (-2, "electrode"), (-3, "module")])
def test_stimulation_error_from_the_device(rig, code, words):
    rig.connect()
    rig.tick(250)
    rig.emu.inject_stimulation_error(code)
    rig.tick(260)
    error = rig.drv.poll_error()
    assert error is not None and words in error
    assert not rig.emu.stimulating


def test_refused_parameters_are_a_fault_with_the_documented_meaning(rig):
    rig.connect()
    rig.emu.forced_result = -2
    rig.tick(250)
    assert "parameter error" in (rig.drv.poll_error() or "")


def test_garbage_on_the_line(rig):
    rig.connect()
    rig.tick(250)
    rig.emu.send_raw(b"\x13\x37garbage")
    rig.tick(250)
    error = rig.drv.poll_error()
    assert error is not None and "garbage" in error


def test_port_closed_in_the_middle(rig):
    rig.connect()
    rig.tick(250)
    rig.pty.close()  # the cable is pulled
    rig.clock.advance(TICK_S)
    rig.drv.write(260)
    error = rig.drv.poll_error()
    assert error is not None and "lost" in error
    rig.drv.stop()  # never raises, never blocks
    rig.drv.keep_alive()


def test_close_stops_the_channel_list(rig):
    rig.connect()
    rig.tick(250)
    rig.drv.close()
    rig.until_received(Command.STOP_CHANNEL_LIST_MODE)
    assert rig.emu.mode == StimulationMode.START and not rig.emu.stimulating


def test_close_with_a_command_in_flight_still_stops(rig):
    rig.connect()
    rig.tick(250)
    rig.clock.advance(0.05)
    rig.drv.write(300)  # goes out; its acknowledgement has not been read when the session closes
    assert rig.drv._in_flight is not None
    rig.drv.close()  # waits at most 100 ms for the answer (nobody services the emulator here), then stops
    rig.until_received(Command.STOP_CHANNEL_LIST_MODE)
    assert rig.emu.log.received[-1].command == Command.STOP_CHANNEL_LIST_MODE
    assert not rig.emu.stimulating


def test_second_station_on_the_same_port_is_refused(rig):
    rig.connect()
    other = RehaStim2Stimulator(rig.pty.path, clock=rig.clock)
    with pytest.raises(DeviceError, match="already in use"):
        other.open(wait=False)


def test_blocking_open_without_a_device_says_why():
    pty = PseudoTerminal()  # a port with nothing answering
    try:
        drv = RehaStim2Stimulator(pty.path, connect_timeout_s=0.05)
        with pytest.raises(DeviceError, match="no Init from the device"):
            drv.open()
        drv.close()
    finally:
        pty.close()


def test_incompatible_protocol_version_refused():
    r = Rig(accepted_versions=frozenset({1}))
    r.emu.version = 2
    try:
        r.drv.open(wait=False)
        r.pump()
        assert "protocol version 2" in (r.drv.poll_error() or "")
        assert not r.emu.connected  # InitAck carried -5
    finally:
        r.close()


def test_current_control_with_electrode_area():
    settings = StimulationSettings(control="current", pulse_width_us=250, electrode_area_cm2=20.0)
    r = Rig(settings)
    try:
        assert r.drv.unit == "mA" and r.drv.intensity_range == (0.0, 40.0)  # 2 mA/cm^2 x 20 cm^2
        r.connect()
        r.tick(55)  # above the limit: clamped
        assert r.emu.delivered().current_ma == 40 and r.emu.delivered().pulse_width_us == 250
    finally:
        r.close()


def test_blocking_open_completes_against_a_running_emulator():
    """The device repeats Init every 500 ms (real time here: the emulator runs in a thread)."""
    import threading

    from fesdash.devices.clock import MonotonicClock

    pty = PseudoTerminal()
    clock = MonotonicClock()
    emu = RehaStim2Emulator(pty, clock)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            emu.service()
            pty.wait_readable(0.002)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    drv = RehaStim2Stimulator(pty.path, clock=clock)
    try:
        drv.open()  # blocks until the channel list is initialised (at most one Init period here)
        assert drv.state == "ready" and drv.poll_error() is None
        assert emu.connected and emu.mode == StimulationMode.INITIALIZED
    finally:
        drv.close()
        stop.set()
        thread.join(1.0)
        pty.close()
