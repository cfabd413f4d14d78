"""The emulated hardware of a station: a stimulator emulator and a force-sensor emulator on pseudo-terminals,
coupled through one virtual participant, serviced together."""

from __future__ import annotations

import select
import time

from fesdash.devices.clock import Clock
from fesdash.devices.emulators.coupling import DEFAULT_FULL_SCALE_NC, ParticipantCoupling
from fesdash.devices.emulators.line_devices import LineSensorEmulator, LineStimulatorEmulator
from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.emulators.rehastim2 import RehaStim2Emulator
from fesdash.science.participant import ParticipantSpec

STIMULATOR_KINDS = ("sciencemode2", "line")


class EmulatedDevices:
    """``stimulator_path`` and ``sensor_path`` are what a station opens (``KIND:/dev/pts/N``)."""

    def __init__(self, spec: ParticipantSpec, clock: Clock, *, stimulator: str = "sciencemode2",
                 sample_period_s: float = 0.01, seed: int | None = None,
                 full_scale_nc: float = DEFAULT_FULL_SCALE_NC, realtime: bool = False) -> None:
        if stimulator not in STIMULATOR_KINDS:
            raise ValueError(f"stimulator must be one of {', '.join(STIMULATOR_KINDS)}, not {stimulator!r}")
        self.clock = clock
        self.stimulator_kind = stimulator
        self.coupling = ParticipantCoupling(spec, clock, sample_period_s, seed=seed,
                                            full_scale_nc=full_scale_nc)
        # realtime (the command line): never wait for the host kernel's tty work (see PseudoTerminal)
        self.realtime = realtime
        self.stimulator_pty = PseudoTerminal(wait_for_kernel=not realtime)
        self.sensor_pty = PseudoTerminal(wait_for_kernel=not realtime)
        if stimulator == "sciencemode2":
            self.stimulator: RehaStim2Emulator | LineStimulatorEmulator = RehaStim2Emulator(
                self.stimulator_pty, clock)
        else:
            self.stimulator = LineStimulatorEmulator(self.stimulator_pty, clock)
        self.sensor = LineSensorEmulator(self.sensor_pty, clock, self.coupling.read_force,
                                         sample_period_s=sample_period_s, button=self.coupling.wants_to_stop)

    @property
    def stimulator_spec(self) -> str:
        return f"{self.stimulator_kind}:{self.stimulator_pty.path}"

    @property
    def sensor_spec(self) -> str:
        return f"line:{self.sensor_pty.path}"

    def service(self) -> None:
        self.stimulator.service()
        if isinstance(self.stimulator, RehaStim2Emulator):
            pulse = self.stimulator.delivered()
            self.coupling.set_pulse(pulse.pulse_width_us, pulse.current_ma)
        else:
            self.coupling.set_intensity(self.stimulator.intensity)
        self.sensor.service()

    def wait(self, timeout_s: float) -> None:
        """Sleep ``timeout_s`` (real time; for the command-line loop), or until a driver writes when the
        terminals wait for the kernel anyway (select on a tty waits for its flip-buffer work too)."""
        if self.realtime:
            time.sleep(max(0.0, timeout_s))
            return
        fds = [t.master_fd for t in (self.stimulator_pty, self.sensor_pty) if not t.closed]
        if fds:
            select.select(fds, [], [], max(0.0, timeout_s))

    def close(self) -> None:
        self.stimulator_pty.close()
        self.sensor_pty.close()
