"""Which devices a station drives: ``FESDASH_STIMULATOR`` / ``--stimulator`` and ``FESDASH_FORCE_SENSOR`` /
``--sensor``, each ``virtual`` (the default) or ``KIND:PORT`` (DESIGN.md section 5).

PORT is any pyserial URL. Device settings may follow a ``#``, as ``name=value`` pairs separated by commas:

    sciencemode2:/dev/ttyUSB0#control=pulse_width,current_ma=20,frequency_hz=25,channel=1,electrode_area_cm2=25
    line:/dev/ttyACM0#unit=%,max=100,lease_ms=200,baudrate=115200                       (stimulator)
    line:/dev/ttyACM1#sample_period_s=0.01,resultant=magnitude,scale_x=1,range_n=200  (force sensor)

The names are listed in ``docs/hardware.md``. Serial devices are opened here; the ScienceMode2 handshake
then completes on the first ticks (the device sends Init every 500 ms), and until it has, the stimulator's
``poll_error`` says it is still connecting, so that no procedure starts on a device that is not ready.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

from fesdash.config import FORCE_SENSOR_KINDS, STIMULATOR_KINDS, Settings, parse_device_spec
from fesdash.devices.base import DeviceError, DeviceSet, Stimulator
from fesdash.devices.clock import Clock
from fesdash.devices.line_protocol.sensor import LineForceSensor
from fesdash.devices.line_protocol.stimulator import LineStimulator
from fesdash.devices.participants import load_participant
from fesdash.devices.sciencemode2.driver import RehaStim2Stimulator
from fesdash.devices.sciencemode2.settings import StimulationSettings
from fesdash.devices.virtual import VirtualParticipant
from fesdash.science.participant import ParticipantSpec


def split_options(port: str, setting: str) -> tuple[str, dict[str, str]]:
    """``/dev/ttyUSB0#a=1,b=2`` -> (``/dev/ttyUSB0``, {a: 1, b: 2})."""
    url, sep, tail = port.partition("#")
    options: dict[str, str] = {}
    if sep and tail.strip():
        for item in tail.split(","):
            name, eq, value = item.partition("=")
            if not eq or not name.strip():
                raise ValueError(f"{setting}: device settings after '#' are name=value pairs separated by "
                                 f"commas, not {item!r}")
            options[name.strip()] = value.strip()
    if not url.strip():
        raise ValueError(f"{setting}: no port before the '#'")
    return url.strip(), options


def _take(options: dict[str, str], name: str, cast: Callable[[str], Any], setting: str, default: Any) -> Any:
    if name not in options:
        return default
    text = options.pop(name)
    try:
        return cast(text)
    except ValueError:
        raise ValueError(f"{setting}: setting {name} has an impossible value {text!r}") from None


def _leftovers(options: dict[str, str], setting: str, known: str) -> None:
    if options:
        raise ValueError(f"{setting}: unknown device setting(s) {', '.join(sorted(options))}; known: {known}")


def make_stimulator(spec: str, clock: Clock, stimulation: StimulationSettings | None = None) -> Stimulator:
    """The stimulator of a ``KIND:PORT[#options]`` spec (not opened)."""
    setting = "FESDASH_STIMULATOR"
    kind, port = parse_device_spec(spec, STIMULATOR_KINDS, setting)
    if port is None:
        raise ValueError(f"{setting}: 'virtual' has no serial stimulator")
    url, options = split_options(port, setting)
    if kind == "sciencemode2":
        if stimulation is None:
            try:
                stimulation = StimulationSettings.from_options(options)
            except ValueError as exc:
                raise ValueError(f"{setting}: {exc}") from None
        elif options:
            raise ValueError(f"{setting}: stimulation settings given twice (in the spec and by the session)")
        return RehaStim2Stimulator(url, stimulation, clock)
    unit = _take(options, "unit", str, setting, "%")
    maximum = _take(options, "max", float, setting, 100.0)
    lease_ms = _take(options, "lease_ms", int, setting, 200)
    baudrate = _take(options, "baudrate", int, setting, 115200)
    _leftovers(options, setting, "unit, max, lease_ms, baudrate")
    return LineStimulator(url, clock, unit=unit, maximum=maximum, lease_ms=lease_ms, baudrate=baudrate)


def make_sensor(spec: str, clock: Clock) -> LineForceSensor:
    setting = "FESDASH_FORCE_SENSOR"
    kind, port = parse_device_spec(spec, FORCE_SENSOR_KINDS, setting)
    if port is None:
        raise ValueError(f"{setting}: 'virtual' has no serial force sensor")
    url, options = split_options(port, setting)
    period = _take(options, "sample_period_s", float, setting, 0.01)
    resultant = _take(options, "resultant", str, setting, "magnitude")
    baudrate = _take(options, "baudrate", int, setting, 115200)
    scale = tuple(_take(options, f"scale_{axis}", float, setting, 1.0) for axis in "xyz")
    range_n = _take(options, "range_n", float, setting, None)
    _leftovers(options, setting, "sample_period_s, resultant, scale_x, scale_y, scale_z, range_n, baudrate")
    return LineForceSensor(url, clock, sample_period_s=period, baudrate=baudrate, scale=scale,  # type: ignore
                           resultant=resultant, range_n=range_n)


def _participant(spec: ParticipantSpec | str | dict | None, settings: Settings) -> ParticipantSpec:
    if isinstance(spec, ParticipantSpec):
        return spec
    return load_participant(spec if spec is not None else settings.virtual_participant)


def open_devices(settings: Settings, participant_spec: ParticipantSpec | str | dict | None, clock: Clock, *,
                 device: str | None = None, period_s: float | None = None,
                 stimulation: StimulationSettings | None = None) -> DeviceSet:
    """Open the station's devices.

    ``device``: ``None`` follows the settings, ``"virtual"`` always gives the virtual participant (for
    training and demonstration), ``"serial"`` the configured hardware (:class:`DeviceError` if none is).
    ``participant_spec`` (a ``ParticipantSpec``, preset name, file or dict; default the setting) is the
    virtual participant's. ``stimulation`` overrides the ScienceMode2 settings of the spec.
    """
    stim_kind, _ = settings.stimulator_spec
    sensor_kind, _ = settings.force_sensor_spec
    configured_virtual = stim_kind == "virtual" and sensor_kind == "virtual"
    if (stim_kind == "virtual") != (sensor_kind == "virtual"):
        raise ValueError("FESDASH_STIMULATOR and FESDASH_FORCE_SENSOR must both be 'virtual' or both be real "
                         f"devices (now {settings.stimulator!r} and {settings.force_sensor!r}): a virtual "
                         "muscle cannot move a real sensor")
    if device not in (None, "virtual", "serial"):
        raise ValueError(f"device must be 'virtual' or 'serial', not {device!r}")
    if device == "virtual" or (device is None and configured_virtual):
        vp = VirtualParticipant(_participant(participant_spec, settings), clock,
                                period_s if period_s is not None else settings.control_period_s)
        vp.stimulator.open()
        vp.sensor.open()
        return DeviceSet(vp.stimulator, vp.sensor, vp.button, True)
    if configured_virtual:
        raise DeviceError("No serial devices are configured on this station (FESDASH_STIMULATOR and "
                          "FESDASH_FORCE_SENSOR are 'virtual').")
    stimulator = make_stimulator(settings.stimulator, clock, stimulation)
    sensor = make_sensor(settings.force_sensor, clock)
    if isinstance(stimulator, RehaStim2Stimulator):
        stimulator.open(wait=False)  # the handshake completes on the ticks
    else:
        stimulator.open()
    try:
        sensor.open()
    except Exception:
        with contextlib.suppress(Exception):
            stimulator.close()
        raise
    return DeviceSet(stimulator, sensor, sensor.button, False)


def make_opener(settings: Settings) -> Callable[[str, Any, Clock, float], DeviceSet]:
    """The runtime's ``opener(device, participant_json, clock, period_s)`` over :func:`open_devices`."""

    def opener(device: str, participant_json: Any, clock: Clock, period_s: float) -> DeviceSet:
        return open_devices(settings, participant_json, clock, device=device, period_s=period_s)

    return opener
