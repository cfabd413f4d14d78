"""Device selection by FESDASH_STIMULATOR / FESDASH_FORCE_SENSOR (KIND:PORT[#settings])."""

from __future__ import annotations

import pytest

from fesdash.config import load_settings
from fesdash.devices.base import DeviceError, ForceSensor, Stimulator
from fesdash.devices.clock import ManualClock
from fesdash.devices.emulators.station import EmulatedDevices
from fesdash.devices.factory import make_opener, make_sensor, make_stimulator, open_devices, split_options
from fesdash.devices.line_protocol.sensor import LineForceSensor
from fesdash.devices.line_protocol.stimulator import LineStimulator
from fesdash.devices.participants import load_participant
from fesdash.devices.sciencemode2.driver import RehaStim2Stimulator
from fesdash.devices.serial_port import hand_over


def test_virtual_by_default():
    devices = open_devices(load_settings(), "paper", ManualClock())
    assert devices.is_virtual and devices.stimulator.kind == "virtual" and devices.button is not None
    assert isinstance(devices.stimulator, Stimulator) and isinstance(devices.sensor, ForceSensor)
    assert devices.sensor.sample_period_s == 0.01


def test_serial_requested_without_hardware_is_refused():
    with pytest.raises(DeviceError, match="No serial devices are configured"):
        open_devices(load_settings(), None, ManualClock(), device="serial")


def test_mixed_virtual_and_real_is_refused():
    settings = load_settings(stimulator="sciencemode2:/dev/null")
    with pytest.raises(ValueError, match="both be 'virtual' or both be real"):
        open_devices(settings, None, ManualClock())


def test_split_options():
    assert split_options("/dev/ttyUSB0#a=1, b = x", "S") == ("/dev/ttyUSB0", {"a": "1", "b": "x"})
    assert split_options("socket://127.0.0.1:7000", "S") == ("socket://127.0.0.1:7000", {})
    with pytest.raises(ValueError, match="name=value"):
        split_options("/dev/x#oops", "FESDASH_STIMULATOR")


def test_sciencemode2_settings_from_the_spec():
    spec = "sciencemode2:/dev/ttyUSB0#control=current,pulse_width_us=250,electrode_area_cm2=10"
    stim = make_stimulator(spec, ManualClock())
    assert isinstance(stim, RehaStim2Stimulator) and stim.port_url == "/dev/ttyUSB0"
    assert stim.unit == "mA" and stim.intensity_range == (0.0, 20.0)  # 2 mA/cm^2 x 10 cm^2
    assert stim.settings.pulse_width_us == 250
    with pytest.raises(ValueError, match="FESDASH_STIMULATOR: unknown stimulation setting 'volts'"):
        make_stimulator("sciencemode2:/dev/ttyUSB0#volts=3", ManualClock())
    with pytest.raises(ValueError, match="frequency_hz must be a number"):
        make_stimulator("sciencemode2:/dev/ttyUSB0#frequency_hz=fast", ManualClock())
    with pytest.raises(ValueError, match="frequency_hz must be 1..50"):
        make_stimulator("sciencemode2:/dev/ttyUSB0#frequency_hz=80", ManualClock())
    with pytest.raises(ValueError, match="current-density limit"):
        make_stimulator("sciencemode2:/dev/ttyUSB0#current_ma=30,electrode_area_cm2=10", ManualClock())


def test_line_settings_from_the_spec():
    stim = make_stimulator("line:loop://#max=80,lease_ms=300", ManualClock())
    assert isinstance(stim, LineStimulator) and stim.intensity_range == (0.0, 80.0) and stim.lease_ms == 300
    sensor = make_sensor("line:loop://#sample_period_s=0.005,resultant=z,scale_x=2.5,range_n=200",
                         ManualClock())
    assert isinstance(sensor, LineForceSensor) and sensor.sample_period_s == 0.005 and sensor.range_n == 200
    assert sensor.resultant == "z" and sensor.scale == (2.5, 1.0, 1.0)
    with pytest.raises(ValueError, match="unknown device setting.*rate"):
        make_sensor("line:loop://#rate=5", ManualClock())
    with pytest.raises(ValueError, match="lease_ms has an impossible value"):
        make_stimulator("line:loop://#lease_ms=long", ManualClock())


@pytest.mark.hardware
def test_serial_devices_through_the_emulators():
    clock = ManualClock()
    emulated = EmulatedDevices(load_participant("paper"), clock)
    settings = load_settings(stimulator=emulated.stimulator_spec, force_sensor=emulated.sensor_spec)
    try:
        devices = make_opener(settings)("serial", None, clock, 0.01)
        assert not devices.is_virtual and devices.button is devices.sensor.button
        assert isinstance(devices.stimulator, RehaStim2Stimulator)
        assert "still connecting" in devices.stimulator.poll_error()
        for _ in range(60):  # the handshake completes on the ticks (the device repeats Init every 0.5 s)
            clock.advance(0.01)
            emulated.service()
            hand_over(devices.stimulator._port, devices.sensor._port)
            devices.stimulator.keep_alive()
            devices.sensor.read_latest()
            emulated.service()
        assert devices.stimulator.poll_error() is None and devices.stimulator.state == "ready"
        assert devices.sensor.read_latest() is not None or devices.sensor.poll_error() is None
        # a second station on the same ports is refused, with the reason
        with pytest.raises(DeviceError, match="already in use"):
            open_devices(settings, None, clock)
        devices.stimulator.close()
        devices.sensor.close()
    finally:
        emulated.close()


@pytest.mark.hardware
def test_sensor_failure_closes_the_stimulator():
    clock = ManualClock()
    emulated = EmulatedDevices(load_participant("paper"), clock)
    settings = load_settings(stimulator=emulated.stimulator_spec, force_sensor="line:/dev/does-not-exist")
    try:
        with pytest.raises(DeviceError, match="cannot open port /dev/does-not-exist"):
            open_devices(settings, None, clock)
        again = RehaStim2Stimulator(emulated.stimulator_pty.path, clock=clock)
        again.open(wait=False)  # the port was released
        again.close()
    finally:
        emulated.close()


def test_rehastim2_port_is_460800_8e1():
    stim = RehaStim2Stimulator("loop://")
    stim.open(wait=False)
    try:
        port = stim._port
        assert (port.baudrate, port.bytesize, port.parity, port.stopbits) == (460800, 8, "E", 1)
        assert not port.rtscts and not port.xonxoff and port.timeout == 0
    finally:
        stim.close()


def test_bad_port_urls_say_why():
    from fesdash.devices.serial_port import open_serial

    with pytest.raises(DeviceError, match="not a serial port pyserial can open"):
        open_serial("nosuchscheme://x", baudrate=9600, what="force sensor")
    with pytest.raises(DeviceError, match="force sensor: cannot open port /dev/nonexistent-tty"):
        open_serial("/dev/nonexistent-tty", baudrate=9600, what="force sensor")
