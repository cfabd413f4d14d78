"""Identification of the modified Hammerstein model from one session's stimulation and force records.

``identify`` (full): the ARX starting guess; the output-error profile over the delay (LAD and dead zone
fitted at each candidate, order 4, the paper's); Table 1 for orders 1..5 and the order rule; if the noise
is uneven (the input disturbance), a second pass weighted by its estimated variance; the delay refined on
the step onsets; the fit % on the held-out tail. ``identify_irc`` (the paper's quick
identification): the IRC alone, with a participant's stored LAD and tau.

Sample alignment: ``force_n[k]`` must be the force at the *end* of the period in which ``u[k]`` was held
(``alignment="end"``, as ``science.plant`` returns it). Records of a control loop that reads the force at
each tick before writing that tick's command pair ``u[k]`` with the force at the period's *start*: pass
``alignment="start"`` and the first record's force is dropped, so the delay is not one sample too long.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fesdash.science.identification.hammerstein import FitRows, IrcShape, filtered_basis, solve, to_irc
from fesdash.science.identification.irc_fit import MAX_ORDER, IrcFit, fit_irc_order, fit_table, select_order
from fesdash.science.identification.lad_fit import arx_initial_guess, refine_output_error
from fesdash.science.identification.noise import noise_sqrt_weights
from fesdash.science.identification.result import IdentificationResult
from fesdash.science.identification.tau import (
    DelayProfile,
    onset_delay,
    onset_windows,
    subsample_minimum,
    tau_paper_rule,
)
from fesdash.science.irc import check_number
from fesdash.science.lad import Lad
from fesdash.science.model import HammersteinModel
from fesdash.science.plant import simulate

MIN_SAMPLES = 200
#: How far (s) the whole-record delay profile may sit from the step rises' own delay before the rises are
#: believed instead. Without fatigue the two agree within about 20 ms (their independent tails); under
#: fatigue the profile falls to 0 to 15 ms for true delays of 80 to 190 ms (`fesdash bench paper`'s
#: population), while the rises stay within about 40 ms of the truth.
PROFILE_TRUST_S = 0.03
MAX_ONSET_ITERATIONS = 4


def _prepare(u, force_n, period_s: float, alignment: str, validation_fraction: float):
    h = check_number(period_s, "period_s", positive=True)
    u = np.asarray(u, dtype=float)
    y = np.asarray(force_n, dtype=float)
    if u.ndim != 1 or y.ndim != 1 or u.size != y.size:
        raise ValueError(f"u, force_n: expected two 1-D arrays of the same length, got {u.shape} "
                         f"and {y.shape}")
    if alignment == "start":
        u, y = u[:-1], y[1:]
    elif alignment != "end":
        raise ValueError(f"alignment: 'end' or 'start', got {alignment!r}")
    if not (np.isfinite(u).all() and np.isfinite(y).all()):
        raise ValueError("u, force_n: contain NaN or infinite values")
    if u.size < MIN_SAMPLES:
        raise ValueError(f"u: too short for an identification ({u.size} samples, at least {MIN_SAMPLES})")
    if np.any(u < 0):
        raise ValueError("u: stimulation cannot be negative")
    u_top = float(u.max())
    if u_top <= 0:
        raise ValueError("u: no stimulation in the data")
    vf = check_number(validation_fraction, "validation_fraction")
    if not 0.0 < vf < 0.9:
        raise ValueError(f"validation_fraction: must be in (0, 0.9), got {vf!r}")
    n_train = int(round(u.size * (1.0 - vf)))
    return u, y, h, u_top, n_train


def _fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    den = float(np.linalg.norm(y - y.mean()))
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / den) if den > 0 else float("nan")


def _finish(u, y, h, n_train, model: HammersteinModel, fits, chosen, paper_rule, mode, t0, initial_lad=None,
            details=None) -> IdentificationResult:
    y_hat = simulate(model, u, h)
    return IdentificationResult(
        model=model,
        tau_paper_rule_s=paper_rule,
        fit_table=tuple(f.row for f in fits),
        order=chosen.shape.order,
        fit_percent=_fit_percent(y[n_train:], y_hat[n_train:]),
        fit_percent_train=_fit_percent(y[:n_train], y_hat[:n_train]),
        mode=mode,
        n_train=n_train,
        n_validation=u.size - n_train,
        initial_lad=initial_lad,
        details={**(details or {}), "compute_s": time.perf_counter() - t0},
    )


def identify(u, force_n, period_s: float, *, alignment: str = "end", validation_fraction: float = 0.2,
             max_tau_s: float = 0.4, max_order: int = MAX_ORDER, fit_order: int = 4,
             onset_rise_s: float = 0.4, weighted: bool = True) -> IdentificationResult:
    """Full identification: LAD, tau and IRC from one experiment (e.g. ``identification_experiment``).

    The delay is chosen on the *profile* of the output error: for each candidate delay the LAD and the IRC
    are fitted (output error, warm-started from the neighbouring delay), and the delay with the smallest
    error wins (MATH.md section 2). Fitting the LAD at one delay and then the delay at that LAD instead
    creeps along the valley where a longer delay trades against a faster LAD. With ``weighted``, a second
    pass weights each sample by the inverse of the force's noise variance, estimated from the first pass
    (``noise.py``: the input disturbance is there only while stimulating). Where the input has steps
    from rest, the delay is finally refined, within a sample of the profile's, on the rises just after
    their onsets (``tau.onset_delay``), which the disturbance has not yet had time to blur, and LAD and
    IRC are refitted at that delay.
    """
    t0 = time.perf_counter()
    u, y, h, u_top, n_train = _prepare(u, force_n, period_s, alignment, validation_fraction)
    max_delay = int(round(check_number(max_tau_s, "max_tau_s", positive=True) / h))
    coarse = max(1, int(round(0.05 / h)))
    plain = FitRows(n_train)
    guess = arx_initial_guess(u, y, n_train, h, u_top)
    d0 = min(max_delay, int(round(guess.block_delay_s / h)))
    start = fit_irc_order(u, y, plain, guess.lad, d0, h, fit_order, guess.t_min, u_top)
    # first pass, unweighted, at the paper's order: delay profile, dead zone and flat top, output error
    profile = DelayProfile(u, y, plain, h, u_top, guess.lad, start.shape)
    d = profile.search(max_delay, coarse)
    delays_tried = len(profile.results)
    oe = profile.results[d]
    shape = fit_irc_order(u, y, plain, oe.lad, d, h, fit_order, oe.shape.t_min, u_top).shape
    oe = refine_output_error(u, y, plain, h, d, shape, oe.lad, u_top)
    rows, sqrt_w = plain, None
    if weighted:
        residual = solve(filtered_basis(u, oe.shape, oe.lad, h), d, y, plain).residual
        sqrt_w = noise_sqrt_weights(u, residual, oe.lad, oe.shape, oe.coefficients, d, h)
        if sqrt_w is not None:
            rows = FitRows(n_train, sqrt_w)
    fit = _pass(u, y, rows, h, u_top, oe.lad, oe.shape, d, max_delay, coarse, sqrt_w is not None,
                fit_order, max_order)
    delays_tried += fit.delays_tried
    lad, chosen, fits, d = fit.lad, fit.chosen, fit.fits, fit.d
    d_profile = d
    d_frac = float(d)
    profile_overruled = False
    # windows from each onset to the rise's first ``onset_rise_s`` after the delay (the profile's + 50 ms)
    windows = onset_windows(u, h, min(max_delay, d + int(round(0.05 / h))), n_train, rise_s=onset_rise_s)
    if not windows:  # sub-sample delay from the profile's parabola (its neighbours at the chosen order)
        errors = {k: refine_output_error(u, y, rows, h, k, chosen.shape, lad, u_top).sse
                  for k in (d - 1, d + 1) if 0 <= k <= max_delay}
        d_frac = subsample_minimum(d, errors.get(d - 1), chosen.sse, errors.get(d + 1))
    else:
        # within a sample of the profile's delay: the two estimates err independently, and either alone
        # has tails (seeds where it is 20 ms off) that the other has not
        def onset(chosen, lad, centre):
            prediction = chosen.coefficients @ filtered_basis(u, chosen.shape, lad, h)
            bounds = None if centre is None else (centre - 1, centre + 1)
            return onset_delay(prediction, y, windows, max_delay, bounds=bounds)

        def refit(d, chosen, lad):
            oe = refine_output_error(u, y, rows, h, d, chosen.shape, lad, u_top)
            fits = fit_table(u, y, rows, oe.lad, d, h, oe.shape.t_min, u_top, max_order)
            return oe.lad, fits, next(f for f in fits if f.shape.order == chosen.shape.order)

        # A whole-record profile far from what the rises say (more than PROFILE_TRUST_S), or at no delay at
        # all (muscle always has an electromechanical delay), has been bent by something the model does
        # not have: a force gain that falls during the run (fatigue) makes a shorter delay with a slower
        # LAD fit better. The rises, each with its own gain, keep their timing: take theirs, refit there,
        # and repeat until it holds still.
        d_free, _, _ = onset(chosen, lad, None)
        centre = d_profile
        if d_free != d_profile and (d_profile == 0 or abs(d_free - d_profile) * h > PROFILE_TRUST_S):
            profile_overruled = True
            for _ in range(MAX_ONSET_ITERATIONS):
                if d_free == d:
                    break
                d = d_free
                lad, fits, chosen = refit(d, chosen, lad)
                d_free, _, _ = onset(chosen, lad, None)
            centre = d
        d_on, d_on_frac, _ = onset(chosen, lad, centre)
        if d_on != d:  # refit LAD and IRC at the onset delay, then look once more
            d = d_on
            lad, fits, chosen = refit(d, chosen, lad)
            d_on, d_on_frac, _ = onset(chosen, lad, centre)
        d_frac = d_on_frac if d_on == d else float(d)
    model = HammersteinModel(to_irc(chosen.coefficients, chosen.shape), lad, d_frac * h)
    details = {"tau_profile_s": d_profile * h, "tau_onset_s": d_frac * h if windows else None,
               "profile_overruled_by_onsets": profile_overruled,
               "weighted": sqrt_w is not None, "delays_tried": delays_tried,
               "arx_fallback": guess.used_fallback, "arx_lad": guess.lad.to_json()}
    return _finish(u, y, h, n_train, model, fits, chosen, tau_paper_rule(u, y, h), "full", t0,
                   initial_lad=guess.lad, details=details)


@dataclass(frozen=True)
class _PassResult:
    lad: Lad
    chosen: IrcFit
    fits: list
    d: int
    delays_tried: int


def _pass(u, y, rows: FitRows, h: float, u_top: float, lad: Lad, shape: IrcShape, d: int, max_delay: int,
          coarse: int, research: bool, fit_order: int, max_order: int) -> _PassResult:
    """The final fitting pass. With ``research`` (the weighted pass): the delay profile again near ``d``,
    the dead zone and flat top at the chosen delay, output error; without it the first pass's LAD, shape
    and delay stay. Then Table 1 and the order rule (refitting the LAD at the chosen order)."""
    tried = 0
    if research:
        profile = DelayProfile(u, y, rows, h, u_top, lad, shape)
        d = profile.search(max_delay, coarse, around=d)
        tried = len(profile.results)
        oe = profile.results[d]
        shape = fit_irc_order(u, y, rows, oe.lad, d, h, fit_order, oe.shape.t_min, u_top).shape
        oe = refine_output_error(u, y, rows, h, d, shape, oe.lad, u_top)
        lad, shape = oe.lad, oe.shape
    fits = fit_table(u, y, rows, lad, d, h, shape.t_min, u_top, max_order)
    chosen = select_order(fits)
    if chosen.shape.order != fit_order:
        oe = refine_output_error(u, y, rows, h, d, chosen.shape, lad, u_top)
        lad = oe.lad
        fits = fit_table(u, y, rows, lad, d, h, oe.shape.t_min, u_top, max_order)
        chosen = next(f for f in fits if f.shape.order == chosen.shape.order)
    return _PassResult(lad, chosen, fits, d, tried)


def identify_irc(u, force_n, period_s: float, lad: Lad, tau_s: float, *, alignment: str = "end",
                 validation_fraction: float = 0.2, max_order: int = MAX_ORDER) -> IdentificationResult:
    """The paper's quick identification: the IRC again, LAD and tau kept from an earlier full one."""
    t0 = time.perf_counter()
    u, y, h, u_top, n_train = _prepare(u, force_n, period_s, alignment, validation_fraction)
    if not isinstance(lad, Lad):
        raise ValueError("lad: expected a Lad (the participant's stored LAD)")
    tau = check_number(tau_s, "tau", non_negative=True)
    rows = FitRows(n_train)
    d = int(round(tau / h))
    fits = fit_table(u, y, rows, lad, d, h, None, u_top, max_order)
    chosen = select_order(fits)
    model = HammersteinModel(to_irc(chosen.coefficients, chosen.shape), lad, tau)
    return _finish(u, y, h, n_train, model, fits, chosen, tau_paper_rule(u, y, h), "irc", t0)
