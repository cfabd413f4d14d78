"""Tuning from an identified model (issue 4, MATH.md section 3).

``tune(name, model, period_s)`` chooses a controller's parameters by minimising the tracking error over
the paper's references (step 10 N, sine 15 N / 8 s, their steady-state windows) *and* over perturbed
models (IRC gain -30 % and +20 %, tau 1.5x, LAD poles -20 % and +20 %, and the worst of these together),
with the paper's input disturbance and sensor noise (fixed seeds: the same noise for every candidate), so
that the result is robust rather than fitted to one model. The controller is always designed on the
*nominal* model; only the simulated participant is perturbed. Every trial goes through the station gate's
slew limit on rises when one is given (``slew_per_s``), so that the design is judged on what reaches the
participant.

Every tunable controller goes through the same search with the same objective and the same budget of
evaluations (a fair comparison): a 3 x 3 (x 3) grid in log space around a model-based starting point, then
Nelder-Mead in log space from the best grid point. The starting points:

- ``pid``: the IMC rule for ``b0 / (s^2 + a1 s + a0) e^(-tau s)`` with closed-loop time ``lam``:
  ``Kp = a1 / (b0 lam)``, ``Ki = a0 / (b0 lam)``, ``Kd = 1 / (b0 lam)``; ``lam = 3 tau`` (at least 0.15 s)
  gives MATH.md's reference point on the paper participant (4.44, 3.33, 2.22). Searched: ``lam`` and
  multipliers of ``Ki`` and ``Kd``. ``pid-plain``: the same, divided by the IRC's mean slope.
- ``hybrid-adrc``: ``wc``, ``wo`` and the TD's ``r``; ``ladrc``: ``wc``, ``wo``.

``tune_paper_order`` is the manual path of the paper (sec. 3.2): TD first, then the ESO until it tracks the
states, then the state feedback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from fesdash.science.closed_loop import simulate_trial
from fesdash.science.controllers.registry import PRESETS, make_controller
from fesdash.science.model import HammersteinModel
from fesdash.science.participant import ParticipantSpec
from fesdash.science.references import SineReference, StepReference

#: What a candidate whose force is not finite costs (N): far above any other, finite for Nelder-Mead.
UNSTABLE_COST = 100.0
#: What a run judged unstable (``TrialRun.stable``: lost or growing error) adds to its own error (N). Its
#: error is bounded (the stimulation is), so a diverging design already costs several N; a flat 100 N
#: instead let a few verdicts on references the muscle cannot follow (an 8 s sine on a slow LAD needs a
#: negative activation on its falling side, and its error grows there whatever the controller does)
#: outweigh everything else, and the search ran to designs that chatter (on the `slow` preset through the
#: gate's slew limit: wo 29.5, step 10 N mean |e| 2.5 N, where wo 10 gives 0.16 N).
UNSTABLE_PENALTY_N = 1.0
#: N of cost per % (of the ceiling) of RMS tick-to-tick stimulation change. Without it the tuner picks
#: chattering loops: with the paper's harsh input noise behind a 0.1 s delay, a fast observer "compensates"
#: white noise it sees too late, the stimulation swings between 0 and the ceiling, and the slow LAD filters
#: that into a small force error. No participant should get that; the weight makes 10 % of activity cost
#: as much as 0.1 N of mean error. The same weight for every controller.
ACTIVITY_WEIGHT_N = 0.01


@dataclass(frozen=True)
class Perturbation:
    irc_gain: float = 1.0
    tau_factor: float = 1.0
    pole_factor: float = 1.0

    def apply(self, model: HammersteinModel) -> HammersteinModel:
        irc = model.irc.scaled(self.irc_gain) if self.irc_gain != 1.0 else model.irc
        lad = model.lad.with_poles_scaled(self.pole_factor) if self.pole_factor != 1.0 else model.lad
        return HammersteinModel(irc, lad, model.tau_s * self.tau_factor)


PERTURBATIONS: tuple[Perturbation, ...] = (
    Perturbation(),
    Perturbation(irc_gain=0.7),
    Perturbation(irc_gain=1.2),
    Perturbation(tau_factor=1.5),
    Perturbation(pole_factor=0.8),
    Perturbation(pole_factor=1.2),
    Perturbation(irc_gain=0.7, tau_factor=1.5, pole_factor=0.8),
)
#: (reference, duration_s): the paper's references at their protocol lengths (MATH.md section 4).
TUNING_REFERENCES = ((StepReference(10.0), 7.0), (SineReference(15.0, 8.0), 16.0))
TUNABLE = ("hybrid-adrc", "ladrc", "pid", "pid-plain")
NOISE_SEED = 20220101


@dataclass(frozen=True)
class TuningResult:
    name: str
    parameters: dict[str, Any]
    cost_n: float                  # mean (|e| + activity penalty) over references x perturbed models (N)
    nominal_cost_n: float          # the same on the nominal model only
    evaluations: int

    def to_json(self) -> dict[str, Any]:
        return {"controller": self.name, "parameters": self.parameters, "cost_n": round(self.cost_n, 4),
                "nominal_cost_n": round(self.nominal_cost_n, 4), "evaluations": self.evaluations}


class Objective:
    """Mean over references x perturbed models of (mean |e| on the steady-state window + the activity
    penalty), for one controller."""

    def __init__(self, name: str, model: HammersteinModel, period_s: float, *, tolerated_max: float,
                 input_noise_std: float, sensor_noise_std: float,
                 perturbations: tuple[Perturbation, ...] = PERTURBATIONS,
                 references: tuple = TUNING_REFERENCES, slew_per_s: float | None = None) -> None:
        self.name, self.model, self.period_s = name, model, period_s
        self.slew_per_s = slew_per_s
        self.references = tuple(_within(r, d, model.f_max_n) for r, d in references)
        if model.f_max_n <= 0:
            raise ValueError(f"model: f_max {model.f_max_n:.3g} N: nothing to track")
        self.cases = [ParticipantSpec(p.apply(model), tolerated_max, input_noise_std, sensor_noise_std,
                                      None, NOISE_SEED + i) for i, p in enumerate(perturbations)]
        self.evaluations = 0

    def costs(self, parameters: dict[str, Any], cases: list[ParticipantSpec] | None = None) -> list[float]:
        self.evaluations += 1
        out = []
        for spec in cases or self.cases:
            for ref, duration in self.references:
                controller = make_controller(self.name, self.period_s, parameters)
                run = simulate_trial(controller, ref, spec, duration, self.period_s, model=self.model,
                                     slew_per_s=self.slew_per_s)
                start, _ = run.window_s
                inside = run.t_s >= start - 1e-9
                error = float(np.mean(np.abs(run.reference_n[inside] - run.force_n[inside])))
                if not math.isfinite(error):
                    out.append(UNSTABLE_COST)
                    continue
                penalty = 0.0 if run.stable else UNSTABLE_PENALTY_N
                out.append(error + ACTIVITY_WEIGHT_N * run.activity_percent + penalty)
        return out

    def __call__(self, parameters: dict[str, Any]) -> float:
        return float(np.mean(self.costs(parameters)))


def _within(reference: Any, duration_s: float, f_max_n: float) -> tuple[Any, float]:
    """The reference, or a smaller one of its kind when the model cannot reach it (a weak participant
    is tuned on what they can do: a step to 0.6 f_max, a sine to 0.8 f_max)."""
    if reference.peak_n <= 0.9 * f_max_n:
        return reference, duration_s
    if isinstance(reference, SineReference):
        return SineReference(round(0.8 * f_max_n, 2), reference.period_s), duration_s
    return StepReference(round(0.6 * f_max_n, 2)), duration_s


# ------------------------------------------------------------------------------ search spaces


def _irc_slope(model: HammersteinModel) -> float:
    irc = model.irc
    return irc.f_max_n / max(irc.t_max - irc.t_min, 1e-6)


def _space(name: str, model: HammersteinModel, period_s: float, base: dict[str, Any] | None = None):
    """(start vector in log space, grid offsets per dimension, builder(x) -> parameters); ``base``
    overrides the preset's fixed parameters (e.g. the options beyond the paper on or off)."""
    lad, tau = model.lad, model.tau_s
    fixed = {**PRESETS.get(name, {}), **(base or {})}
    wo_cap = 0.6 / period_s
    if name in ("pid", "pid-plain"):
        lam0 = max(3.0 * tau, 0.15)
        scale = 1.0 if name == "pid" else 1.0 / _irc_slope(model)

        def build(x):
            lam = math.exp(x[0])
            base = scale / (lad.b0 * lam)
            return {**fixed, "kp": lad.a1 * base, "ki": lad.a0 * base * math.exp(x[1]),
                    "kd": base * math.exp(x[2])}

        # a wide grid: lam x 1/4 .. 4, Ki x 0.37 .. 2.7, Kd x 0.3 .. 3.3 (on the paper participant the best
        # PID sits near lam/4, 2 Ki and Kd/3: a narrow grid left the baseline weaker than it can be)
        return np.array([math.log(lam0), 0.0, 0.0]), [1.4, 1.0, 1.2], build
    if name == "hybrid-adrc":
        def build(x):
            return {**fixed, "wc": math.exp(x[0]), "wo": min(math.exp(x[1]), wo_cap),
                    "td_r": math.exp(x[2])}

        # the TD's r spans three decades (10 .. 1000 on the grid): a slow LAD wants a smooth reference,
        # a fast one hardly any smoothing
        wc0 = min(4.0, 0.4 / max(tau, 0.02))
        return np.array([math.log(wc0), math.log(min(15.0, wo_cap)), math.log(100.0)]), [0.7, 0.7, 2.3], build
    if name == "ladrc":
        def build(x):
            return {**fixed, "wc": math.exp(x[0]), "wo": min(math.exp(x[1]), wo_cap)}

        wc0 = min(4.0, 0.4 / max(tau, 0.02))
        return np.array([math.log(wc0), math.log(min(20.0, wo_cap))]), [0.7, 0.7], build
    raise ValueError(f"controller: {name!r} is not tunable (tunable: {', '.join(TUNABLE)})")


def tune(name: str, model: HammersteinModel, period_s: float, *, tolerated_max: float | None = None,
         input_noise_std: float | None = None, sensor_noise_std: float = 0.05, budget: int = 90,
         perturbations: tuple[Perturbation, ...] = PERTURBATIONS,
         base: dict[str, Any] | None = None, slew_per_s: float | None = None) -> TuningResult:
    """Robust parameters for ``name`` on ``model`` (see the module docstring).

    ``tolerated_max`` is the ceiling (default: the IRC's ``t_max``); ``input_noise_std`` defaults to the
    paper's disturbance read harshly, 0.15 x ``tolerated_max`` (MATH.md section 4). ``budget`` is the number
    of candidate evaluations (the same for every controller). ``base``: fixed parameters over the
    preset's (the searched ones are always set by the search). ``slew_per_s``: the station's slew limit
    on rises (the safety gate's), so that the design is judged on the stimulation that will reach the
    participant (None: unlimited, as in the paper's own simulations).
    """
    if tolerated_max is None:
        tolerated_max = float(model.irc.t_max)
    if input_noise_std is None:
        input_noise_std = 0.15 * tolerated_max
    objective = Objective(name, model, period_s, tolerated_max=tolerated_max,
                          input_noise_std=input_noise_std, sensor_noise_std=sensor_noise_std,
                          perturbations=perturbations, slew_per_s=slew_per_s)
    x0, steps, build = _space(name, model, period_s, base)
    k = len(steps)
    grid = np.stack(np.meshgrid(*[[-s, 0.0, s] for s in steps], indexing="ij"), -1).reshape(-1, k)
    if budget < len(grid) + k + 1:            # a small budget: the centre and a star along each axis
        grid = np.vstack([np.zeros(k), np.diag(steps), -np.diag(steps)])
    cache: dict[tuple, float] = {}

    def f(x: np.ndarray) -> float:
        key = tuple(np.round(x, 6))
        if key not in cache:
            cache[key] = objective(build(x))
        return cache[key]

    best_x, best = x0, math.inf
    for offset in grid:
        value = f(x0 + offset)
        if value < best:
            best_x, best = x0 + offset, value
    remaining = max(budget - len(cache), 0)
    if remaining:
        res = minimize(f, best_x, method="Nelder-Mead",
                       options={"maxfev": remaining, "xatol": 0.02, "fatol": 1e-3,
                                "initial_simplex": best_x + np.vstack([np.zeros(len(steps)),
                                                                       np.diag(np.array(steps) / 2)])})
        if res.fun < best:
            best_x, best = res.x, float(res.fun)
    params = build(best_x)
    nominal = float(np.mean(objective.costs(params, objective.cases[:1])))
    return TuningResult(name, _rounded(params), best, nominal, len(cache))


def _rounded(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (float(f"{v:.4g}") if isinstance(v, float) else v) for k, v in params.items()}


def design_parameters(name: str, model: HammersteinModel, period_s: float, *,
                      tolerated_max: float | None = None, input_noise_std: float | None = None,
                      sensor_noise_std: float = 0.05, base: dict[str, Any] | None = None,
                      slew_per_s: float | None = None) -> dict[str, Any]:
    """The station's design procedure: the robust tuner for the tunable controllers, the paper's
    published values (nothing to choose) for ``hybrid-adrc-paper``. ``slew_per_s``: the station's gate."""
    if name == "hybrid-adrc-paper":
        return {**PRESETS[name], **(base or {})}
    return tune(name, model, period_s, tolerated_max=tolerated_max, input_noise_std=input_noise_std,
                sensor_noise_std=sensor_noise_std, base=base, slew_per_s=slew_per_s).parameters


def tune_paper_order(model: HammersteinModel, period_s: float, *, tolerated_max: float | None = None,
                     input_noise_std: float | None = None, sensor_noise_std: float = 0.05,
                     seed: int = NOISE_SEED) -> TuningResult:
    """The paper's manual path (sec. 3.2), one stage at a time, for ``hybrid-adrc``:

    1. TD: a smooth reference: ``r`` such that the TD takes a 10 N step in half the LAD's 10-90 % rise
       time (``2 sqrt(A / r) = t_rise / 2``).
    2. ESO: "adjusted until it tracks the system states": the ``wo`` (grid 4 .. 0.6 / h) whose delayed-input
       ESO, fed the applied force command of a random staircase, follows the true force best (RMS of
       ``z1 - F``) under the noise.
    3. NLSEF: the ``wc`` (grid 1 .. 12) with the least tracking cost on the references and perturbed models.
    """
    from fesdash.science.adrc.eso import ExtendedStateObserver, linear_eso_config

    if tolerated_max is None:
        tolerated_max = float(model.irc.t_max)
    if input_noise_std is None:
        input_noise_std = 0.15 * tolerated_max
    h = period_s
    t = np.arange(0.0, 10.0, h)
    step = model.lad.step_response(t) / model.lad.dc_gain
    rise = float(t[np.argmax(step >= 0.9)] - t[np.argmax(step >= 0.1)])
    td_r = 4.0 * 10.0 / (0.5 * rise) ** 2

    rng = np.random.default_rng(seed)
    levels = rng.uniform(0.3, 0.9, 12) * tolerated_max
    u = np.repeat(levels, int(round(2.0 / h)))
    spec = ParticipantSpec(model, tolerated_max, input_noise_std, sensor_noise_std, None, seed)
    from fesdash.science.participant import SimulatedParticipant

    d = model.delay_samples(h)
    best_wo, best_rms = None, math.inf
    for wo in np.geomspace(4.0, 0.6 / h, 10):
        sim = SimulatedParticipant(spec, h, seed=seed)
        eso = ExtendedStateObserver(linear_eso_config(float(wo), model.lad.b0, h))
        w = [model.irc.force_scalar(float(x)) for x in u]
        y = 0.0
        sq = 0.0
        for k in range(u.size):
            eso.step(y, w[k - d] if k >= d else 0.0)
            reading = sim.step(float(u[k]))
            y = reading.force_n
            sq += (eso.z1 - reading.true_force_n) ** 2
        rms = math.sqrt(sq / u.size)
        if rms < best_rms:
            best_wo, best_rms = float(wo), rms

    objective = Objective("hybrid-adrc", model, h, tolerated_max=tolerated_max,
                          input_noise_std=input_noise_std, sensor_noise_std=sensor_noise_std)
    best_params, best = {}, math.inf
    for wc in np.geomspace(1.0, 12.0, 8):
        params = {**PRESETS["hybrid-adrc"], "td_r": td_r, "wo": best_wo, "wc": float(wc)}
        cost = objective(params)
        if cost < best:
            best_params, best = params, cost
    nominal = float(np.mean(objective.costs(best_params, objective.cases[:1])))
    return TuningResult("hybrid-adrc", _rounded(best_params), best, nominal, objective.evaluations - 1)
