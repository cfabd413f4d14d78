"""Test doubles of the devices: a stimulator that records every write, a sensor whose readings and faults
the test sets, a participant button. They implement ``devices.base``'s protocols."""

from __future__ import annotations

from fesdash.devices.base import DeviceError, ForceSample
from fesdash.runtime.core import DeviceSet


class RecordingStimulator:
    kind = "test"
    is_virtual = True
    unit = "%"

    def __init__(self, maximum: float = 100.0) -> None:
        self.intensity_range = (0.0, maximum)
        self.output = 0.0          # what the device holds now
        self.writes: list[float] = []
        self.stops = 0
        self.keep_alives = 0
        self.error: str | None = None
        self.fail_writes = False
        self.closed = False

    def open(self) -> None: ...

    def write(self, intensity: float) -> None:
        self.writes.append(intensity)
        if self.fail_writes:
            raise DeviceError("no answer from the stimulator (test)")
        self.output = intensity

    def keep_alive(self) -> None:
        self.keep_alives += 1

    def stop(self) -> None:
        self.stops += 1
        self.output = 0.0

    def poll_error(self) -> str | None:
        return self.error

    def close(self) -> None:
        self.closed = True


class ScriptedSensor:
    kind = "test"
    is_virtual = True

    def __init__(self, clock, period_s: float = 0.01) -> None:
        self.clock = clock
        self.sample_period_s = period_s
        self.force_n = 0.0
        self.silent = False
        self.raise_next = False
        self.error: str | None = None
        self.tares = 0

    def open(self) -> None: ...

    def read_latest(self) -> ForceSample | None:
        if self.raise_next:
            self.raise_next = False
            raise DeviceError("the sensor's line went silent (test)")
        if self.silent:
            return None
        f = self.force_n
        return ForceSample(self.clock.now(), f, 0.0, 0.0, f)

    def tare(self) -> None:
        self.tares += 1

    def poll_error(self) -> str | None:
        return self.error

    def close(self) -> None: ...


class Button:
    def __init__(self) -> None:
        self.pressed = False

    def stop_requested(self) -> bool:
        return self.pressed


class DoubleOpener:
    """A device opener handing out one fresh set of doubles per session (kept for inspection)."""

    def __init__(self, maximum: float = 100.0, is_virtual: bool = True) -> None:
        self.maximum = maximum
        self.is_virtual = is_virtual
        self.last: DeviceSet | None = None

    def __call__(self, device, participant, clock, period_s):
        self.last = DeviceSet(RecordingStimulator(self.maximum), ScriptedSensor(clock, period_s), Button(),
                              self.is_virtual if device == "virtual" else False)
        return self.last


class ListSink:
    def __init__(self) -> None:
        self.samples: list[dict] = []
        self.events: list[dict] = []

    def on_samples(self, batch: list[dict]) -> None:
        self.samples.extend(batch)

    def on_event(self, event: dict) -> None:
        self.events.append(event)

    def kinds(self) -> list[str]:
        return [e["kind"] for e in self.events]


class LoggingStimulator(RecordingStimulator):
    """Appends ``monotonic_s value`` to the file named by ``RUNTIME_TEST_STIM_LOG`` on every write and
    stop, so that a test in another process can see what the control process did to the device."""

    def __init__(self, path: str, maximum: float = 100.0) -> None:
        super().__init__(maximum)
        self._log = open(path, "a", buffering=1)  # noqa: SIM115 (open for the device's lifetime)

    def _note(self, value: float) -> None:
        import time
        self._log.write(f"{time.monotonic():.6f} {value}\n")

    def write(self, intensity: float) -> None:
        super().write(intensity)
        self._note(intensity)

    def stop(self) -> None:
        super().stop()
        self._note(0.0)


class LoggingOpener(DoubleOpener):
    def __call__(self, device, participant, clock, period_s):
        import os
        stim = LoggingStimulator(os.environ["RUNTIME_TEST_STIM_LOG"])
        self.last = DeviceSet(stim, ScriptedSensor(clock, period_s), Button(), True)
        return self.last
