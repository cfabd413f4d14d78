"""The identification run: the experiment of the identification issue, played through the safety gate.

Full mode plays ``identification_experiment`` (steps of three amplitudes with rests, then the slow sine
sweep, about 92 s); the quick mode (``"irc"``) plays the sine sweep alone and re-identifies the IRC with
the participant's stored LAD and delay (paper sec. 2.2.2: LAD and EMD are identified once, the IRC before
each experiment). Both stay within the session's tolerated maximum from the max-voltage test.

The run records what the gate *let through* (not what was asked) and the force it produced, and emits
them with its end for the caller to fit in the web process's worker pool: the fit never runs in the
control process. Alignment is ``"end"`` (``science.identification.identify``'s convention): ``u[k]`` is the
intensity held over one period and ``force_n[k]`` the force read at the tick that ends it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fesdash.runtime.events import StationRefused
from fesdash.runtime.gate import SafetyGate
from fesdash.runtime.procedures.base import Procedure, Step, model_from_json

KIND = "identification"
MODES = ("full", "irc")


class IdentificationRun(Procedure):
    def __init__(self, trial_id: Any, period_s: float, mode: str, u: np.ndarray, tolerated_max: float,
                 model_json: dict | None) -> None:
        super().__init__(trial_id=trial_id, period_s=period_s, kind=KIND,
                         parameters={"mode": mode, "tolerated_max": tolerated_max,
                                     "duration_s": round(len(u) * period_s, 6)})
        self.mode = mode
        self.plan = [float(x) for x in u]
        self.tolerated_max = tolerated_max
        self.model_json = model_json
        self._n = 0
        self._u: list[float] = []
        self._f: list[float] = []

    def on_step(self, t_s: float, force_n: float, applied_last: float, ceiling: float) -> Step:
        if self._n > 0:  # the force that ends the period in which ``applied_last`` was held
            self._u.append(applied_last)
            self._f.append(force_n if math.isfinite(force_n) else math.nan)
        if self._n >= len(self.plan):
            self.finish(self._result(), "The identification experiment is complete; the model is being "
                                        "fitted.")
            return Step(None)
        command = self.plan[self._n]
        self._n += 1
        return Step(command)

    def _result(self) -> dict:
        return {"mode": self.mode, "period_s": self.period_s, "alignment": "end",
                "tolerated_max": self.tolerated_max, "samples": len(self._u),
                "u": list(self._u), "force_n": list(self._f),
                "model_json": self.model_json if self.mode == "irc" else None}

    def partial_result(self) -> dict:
        result = self._result()
        result["complete"] = False
        return result


def make_identification_run(trial_id: Any, period_s: float, gate: SafetyGate, max_voltage_done: bool,
                            mode: str, model_json: Any) -> IdentificationRun:
    """Check the preconditions (refusing with a sentence) and build the run."""
    from fesdash.science.identification import identification_experiment, sine_sweep_experiment

    if mode not in MODES:
        raise StationRefused(f"mode must be 'full' or 'irc' (the quick re-identification of the IRC), "
                             f"not {mode!r}.", 422)
    if not max_voltage_done or gate.tolerated_max is None:
        raise StationRefused("Run the max-voltage test of this session first: the identification stays "
                             "within the participant's tolerated maximum.", 409)
    if mode == "irc":
        if model_json is None:
            raise StationRefused("The quick identification re-fits the IRC of an identified model; this "
                                 "participant has none yet. Run a full identification.", 409)
        model_from_json(model_json)
    top = gate.tolerated_max if gate.clinician_cap is None else min(gate.tolerated_max, gate.clinician_cap)
    if top <= 0:
        raise StationRefused("The tolerated maximum (or the clinician's cap) is zero: nothing to identify.",
                             409)
    u = (identification_experiment(top, period_s) if mode == "full"
         else sine_sweep_experiment(top, period_s))
    return IdentificationRun(trial_id, period_s, mode, np.asarray(u, dtype=float), float(top),
                             model_json if mode == "irc" else None)
