"""The web side's reaction to station events: finish trials, keep the tolerated maximum, fit identified
models in the worker pool, and write the audit log. Called by the recorder on its writer thread, after the
trial's samples up to the event are on disk, inside a transaction the recorder commits."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy.orm import Session

from fesdash.api.hub import jsonable
from fesdash.store.repositories import audit, participants
from fesdash.store.repositories import sessions as sessions_repo
from fesdash.store.repositories import trials as trials_repo

if TYPE_CHECKING:
    from fesdash.api.context import AppContext

log = logging.getLogger("fesdash.api")

#: Station events that go into the audit log as they are (DESIGN.md s. 3, issue 6).
AUDITED = {"procedure_started": "stimulation_started", "procedure_finished": "stimulation_finished",
           "procedure_aborted": "stimulation_aborted", "procedure_refused": "stimulation_refused",
           "stop": "stimulation_stopped",
           "participant_stop": "participant_stop", "estop": "estop", "release": "estop_released",
           "clamp": "clamp", "fault": "fault", "limits": "limits_changed",
           "tolerance_marked": "tolerance_marked"}
#: Arrays in a finished identification's result (the raw experiment) are not copied into the trial row:
#: they are the trial's samples already.
RAW_KEYS = ("u", "force_n", "stimulation", "force", "t_s")
#: Controllers designed in the background as soon as a model is identified (the paper's pair).
PREFETCH_DESIGNS = ("hybrid-adrc", "pid")


class StationEvents:
    def __init__(self, ctx: AppContext) -> None:
        self.ctx = ctx
        self.fits_running = 0

    def after_event(self, db: Session, event: Mapping[str, Any]) -> None:
        kind = str(event.get("kind"))
        trial_id = event.get("trial_id")
        if kind in AUDITED:
            details = {k: v for k, v in event.items() if k not in ("kind", "result")}
            audit.record(db, AUDITED[kind], target=f"trial:{trial_id}" if trial_id is not None else None,
                         details=jsonable(details))
        if trial_id is None:
            if kind == "fault" and self.ctx.station is not None and not self.ctx.station.alive:
                self._control_process_died(db, event.get("reason") or "the control process stopped")
            return
        trial = trials_repo.get_trial(db, int(trial_id))
        if trial is None or trial.status != "running":
            return
        result = event.get("result") or {}
        if kind == "procedure_refused":
            # The station did not run it (refused, or the command came after its deadline): settled here
            # too, since the request that created the trial may have stopped waiting for the answer.
            trials_repo.finish_trial(db, trial, "refused", reason=event.get("reason") or "refused")
        elif kind == "procedure_finished":
            self._finished(db, trial, result, event)
        elif kind == "procedure_aborted":
            trials_repo.finish_trial(db, trial, "aborted", reason=event.get("reason") or "aborted",
                                     result=_slim(result) or None,
                                     metrics=jsonable(result["metrics"]) if result.get("metrics") else None)
            if trial.kind == "max_voltage_test" and result.get("tolerated_max") is not None:
                self._keep_tolerated_max(db, trial, result)

    def _control_process_died(self, db: Session, reason: str) -> None:
        """Its trials end ``aborted`` with their samples (nothing stimulates without the process)."""
        for trial in trials_repo.running_trials(db):
            if trial.kind == "identification" and (trial.result or {}).get("phase") == "fitting":
                continue  # the experiment is complete; only the fit is running, in the worker pool
            trials_repo.finish_trial(db, trial, "aborted", reason=reason)
            trials_repo.add_event(db, trial.id, "fault", None, reason, {})

    def _finished(self, db: Session, trial: Any, result: Mapping[str, Any], event: Mapping[str, Any]) -> None:
        if trial.kind == "max_voltage_test":
            self._keep_tolerated_max(db, trial, result)
            trials_repo.finish_trial(db, trial, "completed", result=_slim(result))
        elif trial.kind == "tracking":
            metrics = result.get("metrics")
            trials_repo.finish_trial(db, trial, "completed", result=_slim(result),
                                     metrics=jsonable(metrics) if metrics is not None else None)
        elif trial.kind == "identification":
            db.flush()
            self._start_fit(db, trial, result)

    def _keep_tolerated_max(self, db: Session, trial: Any, result: Mapping[str, Any]) -> None:
        session = sessions_repo.get_session(db, trial.session_id)
        if session is not None and result.get("tolerated_max") is not None:
            session.tolerated_max = float(result["tolerated_max"])

    # -- identification: the fit runs in the worker pool -----------------------------------------------
    def _start_fit(self, db: Session, trial: Any, result: Mapping[str, Any]) -> None:
        from fesdash.api.workers import fit_identification

        mode = trial.parameters.get("mode", "full")
        u, force = _experiment(db, trial.id, result)
        period_s = float(result.get("period_s") or self.ctx.settings.control_period_s)
        trial.result = {"phase": "fitting", **_slim(result)}
        session = sessions_repo.get_session(db, trial.session_id)
        previous = trial.model  # for the quick mode, the model it re-fits (set when the trial started)
        alignment = str(result.get("alignment") or "start")
        future = self.ctx.pool.submit(fit_identification, mode, u, force, period_s, previous, alignment)
        self.fits_running += 1
        future.add_done_callback(lambda f: self._fit_done(f, trial.id, session.participant_id,
                                                          session.id, mode, result))

    def _fit_done(self, future: Future, trial_id: int, participant_id: int, session_id: int, mode: str,
                  result: Mapping[str, Any]) -> None:
        self.fits_running -= 1
        try:
            with self.ctx.session_factory() as db:
                trial = trials_repo.get_trial(db, trial_id)
                if trial is None:
                    return
                try:
                    fitted = future.result()
                except Exception as exc:  # the fit's message says what was wrong with the data
                    trials_repo.finish_trial(db, trial, "aborted", reason=f"identification failed: {exc}",
                                             result=_slim(result))
                    db.commit()
                    self._announce(session_id, trial_id, "identification_failed", str(exc))
                    return
                row = participants.add_model(db, participant_id, session_id, trial_id, mode,
                                             fitted["model"], fitted["identification"])
                trial.model = fitted["model"]
                trials_repo.finish_trial(db, trial, "completed",
                                         result={**_slim(result), "identification": fitted["identification"],
                                                 "model_id": row.id, "model_version": row.version})
                trials_repo.add_event(db, trial_id, "model_identified", None, None,
                                      {"model_id": row.id, "version": row.version})
                session = sessions_repo.get_session(db, session_id)
                tolerated = session.tolerated_max if session else None
                db.commit()
            self._announce(session_id, trial_id, "model_identified", None)
            for controller in PREFETCH_DESIGNS:  # ready before the clinician asks for a tracking trial
                self.ctx.design(row.id, fitted["model"], controller, tolerated)
        except Exception:
            log.exception("could not store the identification of trial %s", trial_id)

    def _announce(self, session_id: int, trial_id: int, kind: str, reason: str | None) -> None:
        self.ctx.hub.on_event({"kind": kind, "session_id": session_id, "trial_id": trial_id, "t_s": None,
                               "reason": reason})


def _experiment(db: Session, trial_id: int, result: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The experiment's input and measured force: from the finished event when it carries them, else
    the trial's recorded samples (stimulation after the gate, measured force)."""
    for u_key, f_key in (("u", "force_n"), ("stimulation", "force_n"), ("u", "force")):
        if result.get(u_key) is not None and result.get(f_key) is not None:
            return np.asarray(result[u_key], dtype=float), np.asarray(result[f_key], dtype=float)
    samples = trials_repo.read_samples(db, trial_id)
    return samples["stimulation"].copy(), samples["force_n"].copy()


def _slim(result: Mapping[str, Any]) -> dict:
    return jsonable({k: v for k, v in result.items() if k not in RAW_KEYS})
