"""One virtual participant behind the emulated devices: the stimulation that reaches the emulated stimulator
becomes the force the emulated sensor reports (engineer A's ``VirtualParticipant``, on the emulators' clock).

The participant's intensity is in its own units (the presets' 0..100, the paper's PWM duty). The RehaStim2
delivers a charge per pulse, pulse width x current (us x mA = nC), and the coupling maps it linearly::

    u = 100 * pulse_width_us * current_ma / full_scale_nc

With the driver's defaults (pulse-width control at 20 mA) and the default full scale of 500 us x 20 mA,
u = pulse_width_us / 5: the whole 0..500 us range covers the participant's 0..100.
A line-protocol stimulator in "%" drives the participant one to one.
"""

from __future__ import annotations

from fesdash.devices.base import ForceSample
from fesdash.devices.clock import Clock
from fesdash.devices.virtual import VirtualParticipant
from fesdash.science.participant import ParticipantSpec

DEFAULT_FULL_SCALE_NC = 500.0 * 20.0


class ParticipantCoupling:
    def __init__(self, spec: ParticipantSpec, clock: Clock, period_s: float = 0.01, seed: int | None = None,
                 full_scale_nc: float = DEFAULT_FULL_SCALE_NC) -> None:
        if not full_scale_nc > 0:
            raise ValueError(f"full_scale_nc must be positive, not {full_scale_nc}")
        self.participant = VirtualParticipant(spec, clock, period_s, seed=seed)
        self.full_scale_nc = float(full_scale_nc)
        self.participant.stimulator.open()
        self.participant.sensor.open()
        self._intensity = 0.0

    @property
    def intensity(self) -> float:
        return self._intensity

    def set_intensity(self, u: float) -> None:
        """What reaches the muscle now; the emulated device is alive as long as the emulator runs, so the
        virtual stimulator's own watchdog is fed here (the emulated device has its own)."""
        low, high = self.participant.stimulator.intensity_range
        u = min(max(float(u), low), high)
        stim = self.participant.stimulator
        stim.keep_alive()
        if u != self._intensity:
            stim.write(u)
            self._intensity = u

    def set_pulse(self, pulse_width_us: float, current_ma: float) -> None:
        self.set_intensity(100.0 * pulse_width_us * current_ma / self.full_scale_nc)

    def read_force(self) -> ForceSample | None:
        return self.participant.sensor.read_latest()

    def wants_to_stop(self) -> bool:
        return self.participant.button.stop_requested()
