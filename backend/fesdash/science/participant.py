"""A simulated participant: the Hammerstein plant plus what real sessions have (DESIGN.md section 5).

- input-channel disturbance: white Gaussian noise of ``input_noise_std`` (device units) added to the
  stimulation *while it is on* (u > 0; MATH.md section 4: with the stimulator off there is nothing to
  disturb, and an e-stop leaves the muscle at rest);
- sensor noise of ``sensor_noise_std`` (N) on the measured resultant force;
- fatigue: the force gain ``g`` follows
  ``dg/dt = -rate_per_s (u / tolerated_max) g + recovery_per_s (1 - g)``,
  never below ``floor`` (forward Euler at the period: the rates are per second and slow);
- a tolerated maximum: the participant wants to stop while the intensity is above it;
- three force components along a fixed pull direction whose resultant is the force, as the paper's sensor.

Deterministic given the seed: the noise is drawn in blocks from ``numpy.random.default_rng(seed)``, input
and sensor noise side by side, one pair per step whether or not stimulation is on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from fesdash.science.irc import ModelError, check_number
from fesdash.science.model import MODEL_KEYS, HammersteinModel
from fesdash.science.plant import Plant

PARTICIPANT_KEYS = frozenset({"tolerated_max", "input_noise_std", "sensor_noise_std", "fatigue", "seed"})

#: unit pull direction of the force on the three-axis sensor (mostly along z, as a forearm cuff would be).
PULL_DIRECTION = (0.25, 0.35, math.sqrt(1.0 - 0.25 ** 2 - 0.35 ** 2))

_NOISE_BLOCK = 4096


@dataclass(frozen=True, slots=True)
class Fatigue:
    rate_per_s: float
    recovery_per_s: float
    floor: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate_per_s",
                           check_number(self.rate_per_s, "fatigue.rate_per_s", non_negative=True))
        object.__setattr__(self, "recovery_per_s",
                           check_number(self.recovery_per_s, "fatigue.recovery_per_s", non_negative=True))
        floor = check_number(self.floor, "fatigue.floor")
        if not 0.0 < floor <= 1.0:
            raise ModelError(f"fatigue.floor: must be in (0, 1] (a fraction of the fresh force), "
                             f"got {floor!r}")
        object.__setattr__(self, "floor", floor)

    def to_json(self) -> dict:
        return {"rate_per_s": self.rate_per_s, "recovery_per_s": self.recovery_per_s, "floor": self.floor}

    @classmethod
    def from_json(cls, d: Any) -> Fatigue:
        if not isinstance(d, dict):
            raise ModelError(f"fatigue: expected an object or null, got {d!r}")
        unknown = sorted(set(d) - {"rate_per_s", "recovery_per_s", "floor"})
        if unknown:
            raise ModelError(f"fatigue.{unknown[0]}: unknown key")
        for name in ("rate_per_s", "recovery_per_s", "floor"):
            if name not in d:
                raise ModelError(f"fatigue.{name}: missing")
        return cls(d["rate_per_s"], d["recovery_per_s"], d["floor"])


@dataclass(frozen=True, slots=True)
class ParticipantSpec:
    """The whole virtual-participant file of DESIGN.md section 5."""

    model: HammersteinModel
    tolerated_max: float
    input_noise_std: float = 0.0
    sensor_noise_std: float = 0.0
    fatigue: Fatigue | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, HammersteinModel):
            raise ModelError("model: expected a HammersteinModel")
        object.__setattr__(self, "tolerated_max",
                           check_number(self.tolerated_max, "tolerated_max", positive=True))
        object.__setattr__(self, "input_noise_std",
                           check_number(self.input_noise_std, "input_noise_std", non_negative=True))
        object.__setattr__(self, "sensor_noise_std",
                           check_number(self.sensor_noise_std, "sensor_noise_std", non_negative=True))
        if self.fatigue is not None and not isinstance(self.fatigue, Fatigue):
            raise ModelError("fatigue: expected a Fatigue or None")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                                      or self.seed < 0):
            raise ModelError(f"seed: expected a non-negative integer, got {self.seed!r}")

    def replace(self, **changes: Any) -> ParticipantSpec:
        fields = {name: getattr(self, name) for name in self.__dataclass_fields__}
        fields.update(changes)
        return ParticipantSpec(**fields)

    def to_json(self) -> dict:
        """The file's JSON; keys at their defaults (no fatigue, no seed) are left out, so that a file
        written by hand comes back as it was."""
        d = self.model.to_json()
        d["tolerated_max"] = self.tolerated_max
        d["input_noise_std"] = self.input_noise_std
        d["sensor_noise_std"] = self.sensor_noise_std
        if self.fatigue is not None:
            d["fatigue"] = self.fatigue.to_json()
        if self.seed is not None:
            d["seed"] = self.seed
        return d

    @classmethod
    def from_json(cls, d: Any) -> ParticipantSpec:
        """A spec from a participant file's object; ``ModelError`` naming the bad key otherwise."""
        if not isinstance(d, dict):
            raise ModelError(f"participant: expected a JSON object, got {type(d).__name__}")
        model = HammersteinModel.from_json(d, extra_keys=PARTICIPANT_KEYS)
        if "tolerated_max" not in d:
            raise ModelError("tolerated_max: missing (the largest stimulation the participant accepts)")
        fatigue = d.get("fatigue")
        return cls(
            model=model,
            tolerated_max=d["tolerated_max"],
            input_noise_std=d.get("input_noise_std", 0.0),
            sensor_noise_std=d.get("sensor_noise_std", 0.0),
            fatigue=None if fatigue is None else Fatigue.from_json(fatigue),
            seed=d.get("seed"),
        )


class ParticipantReading(NamedTuple):
    """One period's outcome. ``force_n`` is the measured force (the projection on the pull direction,
    with sensor noise; it can dip below 0 at rest, as a tared sensor's does) and the components are
    ``force_n`` times the pull direction, so their resultant is ``|force_n|``."""

    force_n: float
    force_x_n: float
    force_y_n: float
    force_z_n: float
    true_force_n: float
    fatigue_gain: float
    wants_to_stop: bool


class SimulatedParticipant:
    """``step(u)`` once per period. Seed: the argument, else the spec's, else 0 (always deterministic)."""

    def __init__(self, spec: ParticipantSpec, period_s: float, seed: int | None = None,
                 substeps: int = 1) -> None:
        self.spec = spec
        self.period_s = check_number(period_s, "period_s", positive=True)
        self.seed = seed if seed is not None else (spec.seed if spec.seed is not None else 0)
        self.plant = Plant(spec.model, self.period_s, substeps)
        self._irc_force = spec.model.irc.force_scalar
        self._in_std = spec.input_noise_std
        self._sensor_std = spec.sensor_noise_std
        self._tolerated = spec.tolerated_max
        fat = spec.fatigue
        self._fatigue = fat is not None and (fat.rate_per_s > 0.0 or fat.recovery_per_s > 0.0)
        if fat is not None:
            self._fat_rate = fat.rate_per_s * self.period_s / spec.tolerated_max
            self._fat_rec = fat.recovery_per_s * self.period_s
            self._fat_floor = fat.floor
        self.reset()

    def reset(self) -> None:
        self.plant.reset()
        self._rng = np.random.default_rng(self.seed)
        self._noise_in: list[float] = []
        self._noise_sensor: list[float] = []
        self._j = 0
        self._gain = 1.0
        self._refill()

    def _refill(self) -> None:
        block = self._rng.standard_normal((2, _NOISE_BLOCK))
        self._noise_in = block[0].tolist()
        self._noise_sensor = block[1].tolist()
        self._j = 0

    @property
    def fatigue_gain(self) -> float:
        return self._gain

    def step(self, u: float) -> ParticipantReading:
        """Hold stimulation ``u`` (device units) for one period; the reading at the period's end."""
        j = self._j
        if j == _NOISE_BLOCK:
            self._refill()
            j = 0
        self._j = j + 1
        g = self._gain
        # the disturbance acts on the stimulation channel only while it is on (MATH.md section 4)
        w = self._irc_force(u + self._in_std * self._noise_in[j]) * g if u > 0.0 else 0.0
        if self._fatigue:
            g = g + self._fat_rec * (1.0 - g) - self._fat_rate * (u if u > 0.0 else 0.0) * g
            self._gain = g if g > self._fat_floor else self._fat_floor
        true_f = self.plant.step_activation(w)
        f = true_f + self._sensor_std * self._noise_sensor[j]
        dx, dy, dz = PULL_DIRECTION
        return ParticipantReading(f, f * dx, f * dy, f * dz, true_f, self._gain, u > self._tolerated)


def spec_keys() -> frozenset[str]:
    """Every top-level key a participant file may have (besides ignored report keys)."""
    return MODEL_KEYS | PARTICIPANT_KEYS
