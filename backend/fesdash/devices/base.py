"""The device interfaces the control loop drives (DESIGN.md sections 2 and 3).

Only the runtime's safety gate calls ``Stimulator.write``; nothing else in the code base may. Every call
here is made from the control tick and must return quickly: a driver that has to wait for a device (an
acknowledgement, a slow update rate) keeps the newest command and sends it when it can.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class DeviceError(RuntimeError):
    """A device reported an error, timed out, disconnected or sent garbage. The message is the reason a
    clinician reads: the gate turns it into a fault and stimulation goes to zero on the next tick."""


@dataclass(frozen=True, slots=True)
class ForceSample:
    """One reading of the force sensor, in the station clock's seconds (see ``devices.clock``).

    ``force_n`` is the resultant, the quantity that is controlled; ``force_x_n``, ``force_y_n`` and
    ``force_z_n`` are its components, as the paper's three-axis sensor gives them.
    """

    t_s: float
    force_n: float
    force_x_n: float
    force_y_n: float
    force_z_n: float


@runtime_checkable
class Stimulator(Protocol):
    """A stimulator that takes one intensity per control tick on its configured channel.

    ``intensity_range`` is ``(0, maximum)`` in ``unit`` (``"%"`` duty, ``"us"`` pulse width, ``"mA"``);
    the gate never writes outside it.
    """

    kind: str                          # "virtual", "sciencemode2", "line"
    is_virtual: bool
    unit: str
    intensity_range: tuple[float, float]

    def open(self) -> None: ...

    def write(self, intensity: float) -> None:
        """Set the intensity from now on. Called by the safety gate only, once per tick."""

    def keep_alive(self) -> None:
        """Feed the device's watchdog or lease. Called from the control tick, never from a thread of its
        own, so that a hung loop stops the device (DESIGN.md section 3)."""

    def stop(self) -> None:
        """Zero at once, whatever else is pending. Must never block on the device."""

    def poll_error(self) -> str | None:
        """The device's latest error as a sentence, or None. Called every tick."""

    def close(self) -> None: ...


@runtime_checkable
class ForceSensor(Protocol):
    """A force sensor that yields timestamped samples at ``sample_period_s``."""

    kind: str
    is_virtual: bool
    sample_period_s: float

    def open(self) -> None: ...

    def read_latest(self) -> ForceSample | None:
        """The newest sample, or None if none has arrived since the last call."""

    def tare(self) -> None:
        """Take the present reading (at rest) as zero."""

    def poll_error(self) -> str | None: ...

    def close(self) -> None: ...


@runtime_checkable
class ParticipantButton(Protocol):
    """Something through which the participant can ask to stop (the virtual participant asks by itself
    once the intensity passes its tolerated maximum, as a person would)."""

    def stop_requested(self) -> bool: ...


@dataclass
class DeviceSet:
    """What a device opener gives the station: the stimulator, the sensor, the participant's stop button
    where there is one, and whether the devices are virtual (shown as SIMULATED) or real."""

    stimulator: Stimulator
    sensor: ForceSensor
    button: ParticipantButton | None
    is_virtual: bool
