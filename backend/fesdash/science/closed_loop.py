"""Offline closed-loop simulation: a controller driving a simulated participant (DESIGN.md section 1).

One tick, the same order as the station's control loop (DESIGN.md section 2): read the newest force,
run the controller, pass its command through the gate (clamped to ``[0, ceiling]``), hold the result for
one period on the participant. The hot loop is pure Python floats (no numpy per tick): tuning runs
thousands of these, and one 16 s trial at 100 Hz must take well under 16 ms (``fesdash bench sim``).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

from fesdash.science.metrics import TrackingMetrics, compute_metrics
from fesdash.science.participant import ParticipantSpec, SimulatedParticipant
from fesdash.science.references import steady_state_window


@dataclass(frozen=True)
class TrialRun:
    """The record of one simulated trial: one row per tick at ``t_s[k] = k h`` (the force measured at
    that tick, the command the controller gave, the stimulation the gate let through, the observer)."""

    t_s: np.ndarray
    reference_n: np.ndarray
    force_n: np.ndarray
    true_force_n: np.ndarray
    command: np.ndarray
    stimulation: np.ndarray
    z1: np.ndarray
    z2: np.ndarray
    z3: np.ndarray
    fatigue_gain: np.ndarray
    window_s: tuple[float, float]
    ceiling: float
    wanted_to_stop: bool

    @property
    def metrics(self) -> TrackingMetrics:
        return compute_metrics(self.t_s, self.reference_n, self.force_n, self.window_s,
                               stimulation=self.stimulation, ceiling=self.ceiling)

    @property
    def activity_percent(self) -> float:
        """RMS of the tick-to-tick change of the stimulation on the window, in % of the ceiling: how hard
        the command chatters (0 for a smooth one; a loop that estimates and "compensates" white input noise
        through a delay can swing between 0 and the ceiling every few ticks, which no stimulator should)."""
        start, _ = self.window_s
        s = self.stimulation[self.t_s >= start - 1e-9]
        if s.size < 2 or self.ceiling <= 0:
            return 0.0
        return float(np.sqrt(np.mean(np.diff(s) ** 2)) / self.ceiling * 100.0)

    @property
    def stable(self) -> bool:
        """False for a run that diverged or lost the reference.

        Judged on the true force (not the noisy measurement) over the steady-state window, leaving out the
        ticks where the stimulation is at the ceiling and the force below the reference (the target is out
        of reach, e.g. a fatigued muscle: the controller is doing all the gate allows, which is not
        instability). Unstable: anything not finite; the second half's mean |e| above 30 % of the
        reference's peak (not following at all); or a growing error, the last quarter's mean |e| above 3
        times the first quarter's and above 15 % of the peak. A chattering command or a small limit cycle
        against the floor is not "unstable"; it shows in ``activity_percent``, which tuning penalises.
        """
        if not (np.all(np.isfinite(self.force_n)) and np.all(np.isfinite(self.stimulation))):
            return False
        start, _ = self.window_s
        inside = self.t_s >= start - 1e-9
        ref, force = self.reference_n[inside], self.true_force_n[inside]
        out_of_reach = (self.stimulation[inside] >= 0.999 * self.ceiling) & (ref > force)
        err = np.where(out_of_reach, 0.0, np.abs(ref - force))
        if err.size < 8:
            return True
        peak = float(np.max(self.reference_n))
        if peak <= 0:
            return True
        q = err.size // 4
        if float(np.mean(err[err.size // 2:])) > 0.3 * peak:
            return False
        first, last = float(np.mean(err[:q])), float(np.mean(err[-q:]))
        return not (last > 3.0 * first and last > 0.15 * peak)


def simulate_trial(controller: Any, reference: Any, participant: ParticipantSpec, duration_s: float,
                   period_s: float, seed: int | None = None, ceiling: float | None = None, *,
                   model: Any = None, window_s: tuple[float, float] | None = None,
                   slew_per_s: float | None = None) -> TrialRun:
    """Run ``controller`` on ``participant`` for ``duration_s`` at ``period_s``.

    ``model`` is the model the controller is reset with (its design model: the identified one in a
    session; the participant's true model when None). ``ceiling`` defaults to the participant's tolerated
    maximum (what the max-voltage test would find). ``window_s`` defaults to ``steady_state_window``.
    ``slew_per_s`` limits increases of the stimulation per second as the station's safety gate does
    (``runtime.gate``: rises only, never falls); None leaves them unlimited.
    """
    if not (isinstance(duration_s, int | float) and math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s: must be a finite number > 0, got {duration_s!r}")
    if not (isinstance(period_s, int | float) and period_s > 0):
        raise ValueError(f"period_s: must be > 0, got {period_s!r}")
    if slew_per_s is not None and not (math.isfinite(slew_per_s) and slew_per_s > 0):
        raise ValueError(f"slew_per_s: must be a finite number > 0 or None, got {slew_per_s!r}")
    if ceiling is None:
        ceiling = participant.tolerated_max
    h = float(period_s)
    n = int(round(duration_s / h)) + 1
    sim = SimulatedParticipant(participant, h, seed=seed)
    controller.reset(reference, participant.model if model is None else model, float(ceiling))

    t_s = [k * h for k in range(n)]
    # array.array rows: as fast to fill as lists, and numpy takes them without a per-element conversion
    ref, force, true_force, command, stim, z1, z2, z3, gain = (array("d", bytes(8 * n)) for _ in range(9))
    ctrl_step = controller.step
    sim_step = sim.step
    ref_value = reference.value
    has_observer = not math.isnan(controller.observer_state[0])
    eso = getattr(controller, "eso", None)          # the ADRC family's observer, read without a call
    cap = float(ceiling)
    rise = math.inf if slew_per_s is None else float(slew_per_s) * h   # the largest increase per tick
    y = 0.0
    y_true = 0.0
    g = 1.0
    applied = 0.0
    stop = False
    for k in range(n):
        t = t_s[k]
        u = ctrl_step(t, y, applied)
        # the gate: NaN -> 0, [0, ceiling], then the slew limit on rises (the order of runtime.gate)
        target = 0.0 if not u > 0.0 else (u if u < cap else cap)
        applied = target if target <= applied + rise else applied + rise
        ref[k] = ref_value(t)
        force[k] = y
        true_force[k] = y_true
        command[k] = u
        stim[k] = applied
        gain[k] = g
        if eso is not None:
            z1[k] = eso.z1
            z2[k] = eso.z2
            z3[k] = eso.z3
        elif has_observer:
            z1[k], z2[k], z3[k] = controller.observer_state
        reading = sim_step(applied)
        y = reading.force_n
        y_true = reading.true_force_n
        g = reading.fatigue_gain
        stop = stop or reading.wants_to_stop

    def arr(a: array) -> np.ndarray:
        return np.frombuffer(a, dtype=float)

    nan = np.full(n, np.nan)
    return TrialRun(
        t_s=np.arange(n) * h, reference_n=arr(ref), force_n=arr(force),
        true_force_n=arr(true_force), command=arr(command), stimulation=arr(stim),
        z1=arr(z1) if has_observer else nan, z2=arr(z2) if has_observer else nan.copy(),
        z3=arr(z3) if has_observer else nan.copy(), fatigue_gain=arr(gain),
        window_s=window_s or steady_state_window(reference, duration_s), ceiling=cap, wanted_to_stop=stop)


def mean_abs_error(controller: Any, reference: Any, participant: ParticipantSpec, duration_s: float,
                   period_s: float, seed: int | None = None, *, model: Any = None,
                   window_s: tuple[float, float] | None = None) -> float:
    """Just the mean |e| on the window (tuning's inner loop): no arrays kept beyond the window's sum."""
    run = simulate_trial(controller, reference, participant, duration_s, period_s, seed, model=model,
                         window_s=window_s)
    if not run.stable:
        return math.inf
    start, end = run.window_s
    inside = (run.t_s >= start - 1e-9) & (run.t_s <= end + 1e-9)
    return float(np.mean(np.abs(run.reference_n[inside] - run.force_n[inside])))


@dataclass(frozen=True)
class StaircaseResult:
    """The max-voltage test on a simulated participant: the levels tried, the force each one gave (mean of
    its last 0.3 s, a static point of the IRC), and the largest level accepted."""

    tolerated_max: float
    levels: tuple[float, ...]
    forces_n: tuple[float, ...]
    stopped: bool


def max_voltage_staircase(participant: ParticipantSpec, period_s: float, seed: int | None = None, *,
                          start: float = 10.0, step: float = 5.0, hold_s: float = 1.0,
                          device_max: float = 100.0) -> StaircaseResult:
    """The max-voltage test (paper sec. 2.2.2; DESIGN.md section 3): a staircase from ``start`` by ``step``,
    each level held ``hold_s``, until the participant asks to stop (the intensity passed what they
    tolerate) or the device's maximum; the tolerated maximum is the last level held without a stop.
    Stimulation is off the moment they ask."""
    sim = SimulatedParticipant(participant, period_s, seed=seed)
    n_hold = max(int(round(hold_s / period_s)), 1)
    n_tail = max(int(round(0.3 / period_s)), 1)
    levels, forces = [], []
    tolerated = 0.0
    level = start
    stopped = False
    while level <= device_max + 1e-9 and not stopped:
        tail = []
        for k in range(n_hold):
            reading = sim.step(level)
            if reading.wants_to_stop:
                stopped = True
                break
            if k >= n_hold - n_tail:
                tail.append(reading.force_n)
        if stopped:
            break
        levels.append(level)
        forces.append(float(np.mean(tail)))
        tolerated = level
        level += step
    return StaircaseResult(tolerated, tuple(levels), tuple(forces), stopped)
