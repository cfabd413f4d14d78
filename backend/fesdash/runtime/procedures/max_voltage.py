"""The max-voltage test: a staircase that finds the highest intensity the participant tolerates.

From ``start``, the intensity rises by ``step`` every ``step_duration_s`` up to ``ceiling`` (the last level is
the ceiling itself when the steps do not land on it). The clinician marks the moment the participant asks
to stop (``mark_tolerance``); the participant's own stop does the same (the virtual participant asks by
itself once the intensity passes its tolerated maximum, as a person would).

**The rule for the tolerated maximum**: it is the highest level that was *held for its whole duration
before* the mark. The level during which the participant asked to stop was not tolerated, even in part.
A mark during the first level leaves no tolerated maximum (the result says so; start lower). Holding the
last level (the ceiling) to its end without a mark makes the ceiling the tolerated maximum, and ends the
test safely. Either way the gate then ramps the stimulation down.

The force at each level is recorded (mean and standard deviation over the second half of the hold, when
the activation dynamics have settled, paper sec. 2.2.2: "the first 2 s is dynamic response"); the levels
give a first look at ``t_min`` (the lowest level with a clear force) and at saturation (where the force
stops rising).
"""

from __future__ import annotations

import math

from fesdash.runtime.events import StationRefused
from fesdash.runtime.procedures.base import Procedure, Step, check_positive

KIND = "max_voltage_test"
#: Default staircase, as fractions of the device's range (10 %, then +5 % every 2 s).
DEFAULT_START_FRACTION = 0.10
DEFAULT_STEP_FRACTION = 0.05
DEFAULT_STEP_DURATION_S = 2.0
#: A level "gives force" when its settled mean exceeds this (a first look at t_min), newtons.
FORCE_ONSET_N = 0.5
#: Bounds of the staircase: the default has 19 levels over 38 s. The plan is counted before it is built,
#: and a test beyond these is refused (422 naming the bound), since the station builds the plan between
#: two ticks of the control loop (a staircase of 1e7 levels once blocked it for 12 s). A test may last at
#: most a whole session's default stimulation time (``gate.DEFAULT_MAX_STIMULATION_S``).
MAX_LEVELS = 100
MAX_TEST_DURATION_S = 1800.0


def staircase_size(start: float, step: float, ceiling: float) -> int:
    """How many levels ``staircase_levels`` returns, without building them."""
    n = math.floor((ceiling - start + 1e-9) / step) + 1 if ceiling >= start - 1e-9 else 0
    last = start + (n - 1) * step
    return n + (1 if n == 0 or last < ceiling - 1e-9 else 0)


def staircase_levels(start: float, step: float, ceiling: float) -> list[float]:
    """``start, start + step, ...`` up to ``ceiling``; the ceiling itself ends the list."""
    levels = []
    k = 0
    while True:
        level = start + k * step
        if level > ceiling + 1e-9:
            break
        levels.append(round(level, 9))
        k += 1
    if not levels or levels[-1] < ceiling - 1e-9:
        levels.append(float(ceiling))
    return levels


class MaxVoltageTest(Procedure):
    def __init__(self, trial_id: int, period_s: float, device_max: float, *, start: float | None = None,
                 step: float | None = None, step_duration_s: float | None = None,
                 ceiling: float | None = None) -> None:
        start = check_positive("start", device_max * DEFAULT_START_FRACTION if start is None else start)
        step = check_positive("step", device_max * DEFAULT_STEP_FRACTION if step is None else step)
        step_duration_s = check_positive(
            "step_duration_s", DEFAULT_STEP_DURATION_S if step_duration_s is None else step_duration_s)
        ceiling = check_positive("ceiling", device_max if ceiling is None else ceiling)
        if ceiling > device_max:
            raise StationRefused(f"ceiling {ceiling:g} is above the stimulator's maximum of {device_max:g}.",
                                 422)
        if start > ceiling:
            raise StationRefused(f"start {start:g} is above the test's ceiling of {ceiling:g}.", 422)
        if step_duration_s < 10 * period_s or step_duration_s > 60:
            raise StationRefused("step_duration_s must be between ten control periods and 60 s.", 422)
        n_levels = staircase_size(start, step, ceiling)
        if n_levels > MAX_LEVELS:
            raise StationRefused(f"step: the staircase from {start:g} to {ceiling:g} in steps of {step:g} "
                                 f"has {n_levels} levels; at most {MAX_LEVELS} are allowed (take a larger "
                                 "step).", 422)
        if n_levels * step_duration_s > MAX_TEST_DURATION_S:
            raise StationRefused(f"step_duration_s: {n_levels} levels of {step_duration_s:g} s last "
                                 f"{n_levels * step_duration_s:g} s; the test may last at most "
                                 f"{MAX_TEST_DURATION_S:g} s (take shorter or fewer steps).", 422)
        super().__init__(trial_id=trial_id, period_s=period_s, kind=KIND,
                         parameters={"start": start, "step": step, "step_duration_s": step_duration_s,
                                     "ceiling": ceiling},
                         test_ceiling=ceiling)
        self.levels = staircase_levels(start, step, ceiling)
        self.ticks_per_level = max(1, round(step_duration_s / period_s))
        self._settle_tick = self.ticks_per_level // 2
        self._n = 0                                   # ticks since the start
        self._sums = [[0.0, 0.0, 0] for _ in self.levels]  # settled force: sum, sum of squares, count

    @property
    def level_index(self) -> int:
        return min(self._n // self.ticks_per_level, len(self.levels))

    def on_step(self, t_s: float, force_n: float, applied_last: float, ceiling: float) -> Step:
        # ``force_n`` is the response to the level applied over the past period: book it to that level.
        if self._n > 0:
            done_tick = self._n - 1
            i = done_tick // self.ticks_per_level
            if i < len(self.levels) and done_tick % self.ticks_per_level >= self._settle_tick \
                    and math.isfinite(force_n):
                acc = self._sums[i]
                acc[0] += force_n
                acc[1] += force_n * force_n
                acc[2] += 1
        i = self._n // self.ticks_per_level
        if i >= len(self.levels):
            n = len(self.levels)
            result = self._result(tolerated=self.levels[-1], held=n, ended_by="ceiling_reached")
            self.finish(result, "The ceiling was held without a mark; the ceiling is the tolerated maximum.")
            return Step(None)
        self._n += 1
        return Step(self.levels[i])

    def mark_tolerance(self, t_s: float) -> None:
        self._mark("tolerance_marked")

    def participant_stop(self, t_s: float) -> None:
        self._mark("participant_stop")

    def _mark(self, ended_by: str) -> None:
        if self.done:
            return
        # The level being applied now is the one the participant did not tolerate.
        current = max(0, (self._n - 1) // self.ticks_per_level)
        tolerated = self.levels[current - 1] if current > 0 else None
        reason = ("The tolerated maximum is the last level held before the participant asked to stop."
                  if tolerated is not None else
                  "The participant asked to stop during the first level: no tolerated maximum (start lower).")
        self.finish(self._result(tolerated=tolerated, held=current, ended_by=ended_by), reason)

    def _result(self, tolerated: float | None, held: int, ended_by: str) -> dict:
        levels = []
        for i, level in enumerate(self.levels):
            s, ss, n = self._sums[i]
            if i > held:
                break
            mean = s / n if n else math.nan
            std = math.sqrt(max(ss / n - mean * mean, 0.0)) if n else math.nan
            levels.append({"intensity": level, "force_n": _num(mean), "force_std_n": _num(std),
                           "samples": n, "held": i < held})
        onset = next((lv["intensity"] for lv in levels if lv["force_n"] is not None
                      and lv["force_n"] > FORCE_ONSET_N), None)
        forces = [lv["force_n"] for lv in levels if lv["force_n"] is not None]
        return {"tolerated_max": tolerated, "ended_by": ended_by, "levels": levels,
                "first_force_level": onset, "max_force_n": max(forces) if forces else None,
                "rule": "the highest level held for its whole duration before the participant asked to stop"}

    def partial_result(self) -> dict:
        return self._result(tolerated=None, held=max(0, (self._n - 1) // self.ticks_per_level),
                            ended_by="aborted")


def _num(x: float) -> float | None:
    return round(x, 6) if math.isfinite(x) else None
