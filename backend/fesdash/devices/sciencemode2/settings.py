"""How the control signal becomes RehaStim2 pulses: the session's stimulation settings.

The controller's command is in device units: with ``control="pulse_width"`` it is the pulse width in us
at a fixed current, with ``control="current"`` the current in mA at a fixed pulse width. The range is the
device's (Table 1: 0..500 us, 0..130 mA) narrowed by the settings, and, when the electrode area is known,
by the current-density limit of the RehaStim2 manual (DESIGN.md s. 3: at most 2 mA/cm^2 of electrode).

Zero is zero on both: the document's text layer loses it, but pyScienceMode quotes the StartChannelListMode
table as "in current version [20, 500] us, if (pw < 20) then pw = 20", so a pulse width of 0 at a fixed
current could still give 20 us pulses; an intensity that rounds to zero therefore sends 0 us *and* 0 mA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from fesdash.devices.sciencemode2.commands import (
    CHANNELS,
    MAX_CURRENT_MA,
    MAX_PULSE_WIDTH_US,
    MIN_INTERVAL_MS,
    ChannelListConfig,
    ChannelPulse,
)

#: RehaStim2 manual, quoted in DESIGN.md section 3.
MAX_CURRENT_DENSITY_MA_PER_CM2 = 2.0

CONTROLS = ("pulse_width", "current")


@dataclass(frozen=True, slots=True)
class StimulationSettings:
    control: str = "pulse_width"
    channel: int = 1
    frequency_hz: float = 25.0          # the paper's PWM period of 40 ms
    current_ma: int = 20                # the fixed current when control == "pulse_width"
    pulse_width_us: int = 300           # the fixed pulse width when control == "current"
    max_pulse_width_us: int = MAX_PULSE_WIDTH_US
    max_current_ma: int = MAX_CURRENT_MA
    electrode_area_cm2: float | None = None
    pulse_mode: int = 0                 # 0 single pulses, 1 doublets, 2 triplets

    def __post_init__(self) -> None:
        if self.control not in CONTROLS:
            raise ValueError(f"control must be one of {', '.join(CONTROLS)}, not {self.control!r}")
        if self.channel not in CHANNELS:
            raise ValueError(f"channel must be 1..8, not {self.channel}")
        if not (math.isfinite(self.frequency_hz) and 1.0 <= self.frequency_hz <= 50.0):
            raise ValueError(f"frequency_hz must be 1..50 Hz (RehaStim2, Table 1), not {self.frequency_hz}")
        if not 0 < self.max_pulse_width_us <= MAX_PULSE_WIDTH_US:
            raise ValueError(f"max_pulse_width_us must be 1..{MAX_PULSE_WIDTH_US}, "
                             f"not {self.max_pulse_width_us}")
        if not 0 < self.max_current_ma <= MAX_CURRENT_MA:
            raise ValueError(f"max_current_ma must be 1..{MAX_CURRENT_MA}, not {self.max_current_ma}")
        if not 0 < self.current_ma <= self.max_current_ma:
            raise ValueError(f"current_ma must be 1..max_current_ma ({self.max_current_ma}), "
                             f"not {self.current_ma}")
        if not 0 < self.pulse_width_us <= self.max_pulse_width_us:
            raise ValueError(f"pulse_width_us must be 1..max_pulse_width_us ({self.max_pulse_width_us}), "
                             f"not {self.pulse_width_us}")
        if self.pulse_mode not in (0, 1, 2):
            raise ValueError(f"pulse_mode must be 0 (single), 1 (doublet) or 2 (triplet), "
                             f"not {self.pulse_mode}")
        if self.electrode_area_cm2 is not None:
            if not (math.isfinite(self.electrode_area_cm2) and self.electrode_area_cm2 > 0):
                raise ValueError(f"electrode_area_cm2 must be a positive area, not {self.electrode_area_cm2}")
            limit = self.current_limit_ma
            if self.control == "pulse_width" and self.current_ma > limit:
                raise ValueError(f"current_ma {self.current_ma} exceeds the current-density limit: "
                                 f"{MAX_CURRENT_DENSITY_MA_PER_CM2} mA/cm^2 x {self.electrode_area_cm2} "
                                 f"cm^2 = {limit} mA")
            if self.control == "current" and limit < 1:
                raise ValueError(f"electrode_area_cm2 {self.electrode_area_cm2} allows less than 1 mA")

    @property
    def current_limit_ma(self) -> int:
        """The highest whole current allowed: the settings' maximum and the current-density limit."""
        limit = self.max_current_ma
        if self.electrode_area_cm2 is not None:
            limit = min(limit, math.floor(MAX_CURRENT_DENSITY_MA_PER_CM2 * self.electrode_area_cm2 + 1e-9))
        return limit

    @property
    def unit(self) -> str:
        return "us" if self.control == "pulse_width" else "mA"

    @property
    def intensity_range(self) -> tuple[float, float]:
        top = self.max_pulse_width_us if self.control == "pulse_width" else self.current_limit_ma
        return (0.0, float(top))

    @property
    def main_interval_ms(self) -> float:
        """1 / frequency on the device's 0.5 ms grid (t1 = coded * 0.5 ms + 1 ms), at least 8 ms."""
        coded = round((1000.0 / self.frequency_hz - 1.0) / 0.5)
        return max(MIN_INTERVAL_MS, coded * 0.5 + 1.0)

    @property
    def period_s(self) -> float:
        return self.main_interval_ms / 1000.0

    def channel_list(self) -> ChannelListConfig:
        return ChannelListConfig(active_channels=(self.channel,), main_interval_ms=self.main_interval_ms)

    def pulse(self, intensity: float) -> ChannelPulse:
        """The pulse for an intensity in device units, clamped to the range (the gate never asks for more)."""
        low, high = self.intensity_range
        value = round(min(max(intensity, low), high))
        if value <= 0:
            return ChannelPulse(0, 0, self.pulse_mode)
        if self.control == "pulse_width":
            return ChannelPulse(value, self.current_ma, self.pulse_mode)
        return ChannelPulse(self.pulse_width_us, value, self.pulse_mode)

    @classmethod
    def from_options(cls, options: dict[str, str]) -> StimulationSettings:
        """From ``name=value`` strings (the ``#...`` part of ``FESDASH_STIMULATOR``); names are the fields."""
        known = {f.name: f for f in fields(cls)}
        values: dict[str, object] = {}
        for name, text in options.items():
            if name not in known:
                raise ValueError(f"unknown stimulation setting {name!r}; known: {', '.join(known)}")
            try:
                if name == "control":
                    values[name] = text
                elif name in ("frequency_hz", "electrode_area_cm2"):
                    values[name] = float(text)
                else:
                    values[name] = int(text)
            except ValueError:
                raise ValueError(f"stimulation setting {name} must be a number, not {text!r}") from None
        return cls(**values)
