"""``/api/trials``: list (filtered, paginated), read, notes and pain rating, samples as CSV or JSON, and
the self-contained report page."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.responses import HTMLResponse, JSONResponse, Response

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import CurrentUser, SessionDep
from fesdash.api.hub import jsonable
from fesdash.api.schemas.common import Offset, Page, PathId, QueryId
from fesdash.api.schemas.trials import TrialEventOut, TrialOut, TrialPatch, TrialSummary
from fesdash.reports.exports import samples_csv, samples_json
from fesdash.store.models import Trial
from fesdash.store.repositories import audit, participants
from fesdash.store.repositories import sessions as sessions_repo
from fesdash.store.repositories import trials as trials_repo

router = APIRouter(prefix="/trials", tags=["trials"])
NOT_FOUND = {404: {"description": "no such trial"}}
Kind = Literal["max_voltage_test", "identification", "tracking"]
Status = Literal["running", "completed", "aborted", "interrupted", "refused"]


def _get(db, trial_id: int) -> Trial:  # noqa: ANN001
    row = trials_repo.get_trial(db, trial_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no trial {trial_id}")
    return row


def _participant(db, trial: Trial):  # noqa: ANN001, ANN202
    session = sessions_repo.get_session(db, trial.session_id)
    return participants.get_participant(db, session.participant_id)


def trial_out(db, trial: Trial) -> TrialOut:  # noqa: ANN001
    p = _participant(db, trial)
    events = [TrialEventOut.model_validate(e) for e in trials_repo.list_events(db, trial.id)]
    summary = TrialSummary.model_validate(trial).model_dump()
    if trial.status == "running":
        summary["sample_count"] = trials_repo.count_samples(db, trial.id)
    return TrialOut(**summary, participant_id=p.id, participant_code=p.code, model=trial.model,
                    result=jsonable(trial.result) if trial.result is not None else None, events=events)


def _meta(db, trial: Trial) -> dict:  # noqa: ANN001
    p = _participant(db, trial)
    return jsonable({"participant_code": p.code, "trial_id": trial.id, "session_id": trial.session_id,
                     "kind": trial.kind, "status": trial.status, "reason": trial.reason,
                     "started_at": trial.started_at.isoformat(),
                     "ended_at": trial.ended_at.isoformat() if trial.ended_at else None,
                     "parameters": trial.parameters, "model": trial.model, "metrics": trial.metrics,
                     "notes": trial.notes, "pain_rating": trial.pain_rating,
                     "sample_count": trials_repo.count_samples(db, trial.id)})


@router.get("", response_model=Page[TrialSummary])
def list_trials(user: CurrentUser, db: SessionDep, participant_id: QueryId = None,
                session_id: QueryId = None, kind: Kind | None = None,
                status_: Annotated[Status | None, Query(alias="status")] = None,
                limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                offset: Offset = 0) -> dict:
    rows, total = trials_repo.list_trials(db, participant_id=participant_id, session_id=session_id, kind=kind,
                                          status=status_, limit=limit, offset=offset)
    return {"items": rows, "total": total, "limit": limit, "offset": offset}


@router.get("/{trial_id}", response_model=TrialOut, responses=NOT_FOUND)
def get_trial(trial_id: PathId, user: CurrentUser, db: SessionDep) -> TrialOut:
    return trial_out(db, _get(db, trial_id))


@router.patch("/{trial_id}", response_model=TrialOut, responses=NOT_FOUND)
def update_trial(trial_id: PathId, body: TrialPatch, user: CurrentUser, request: Request,
                 db: SessionDep) -> TrialOut:
    """Notes and the participant's pain rating (0-10)."""
    trial = _get(db, trial_id)
    changes = body.model_dump(exclude_unset=True)
    if "notes" in changes:
        trial.notes = changes["notes"] or ""
    if "pain_rating" in changes:
        trial.pain_rating = changes["pain_rating"]
    if changes:
        audit.record(db, "trial_annotated", user=user, target=f"trial:{trial.id}", details=changes,
                     ip=client_ip(request))
    db.commit()
    return trial_out(db, trial)


@router.get("/{trial_id}/samples", responses={**NOT_FOUND, 200: {"content": {"text/csv": {},
                                                                            "application/json": {}}}})
def get_samples(trial_id: PathId, user: CurrentUser, db: SessionDep,
                format: Literal["csv", "json"] = "csv") -> Response:  # noqa: A002
    """Every sample of the trial, one row per control tick: CSV with ``#`` header lines (participant code,
    parameters, model, units), or JSON."""
    trial = _get(db, trial_id)
    meta = _meta(db, trial)
    samples = trials_repo.read_samples(db, trial.id)
    name = f"trial-{trial.id}-{meta['participant_code']}"
    if format == "json":
        return JSONResponse(samples_json(meta, samples),
                            headers={"Content-Disposition": f'inline; filename="{name}.json"'})
    return Response(samples_csv(meta, samples), media_type="text/csv; charset=utf-8",
                    headers={"Content-Disposition": f'attachment; filename="{name}.csv"'})


@router.get("/{trial_id}/report", response_class=HTMLResponse, responses=NOT_FOUND)
def get_report(trial_id: PathId, user: CurrentUser, db: SessionDep) -> HTMLResponse:
    """A self-contained HTML page: the figures (plotly.js inlined) and the statistics table."""
    from fesdash.reports.trial_report import report_html

    trial = _get(db, trial_id)
    events = [{"t_s": e.t_s, "kind": e.kind, "reason": e.reason} for e in trials_repo.list_events(db,
                                                                                                  trial.id)]
    return HTMLResponse(report_html(_meta(db, trial), trials_repo.read_samples(db, trial.id), events))
