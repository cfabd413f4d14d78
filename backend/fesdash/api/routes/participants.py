"""``/api/participants``: list, create, read, edit, model history, export whole, delete whole (admin)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from fastapi.responses import JSONResponse

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import AdminUser, ContextDep, CurrentUser, SessionDep
from fesdash.api.hub import jsonable
from fesdash.api.schemas.common import Offset, Page, PathId
from fesdash.api.schemas.participants import ModelOut, ParticipantIn, ParticipantOut, ParticipantPatch
from fesdash.store.models import Participant
from fesdash.store.repositories import audit, participants
from fesdash.store.repositories import sessions as sessions_repo
from fesdash.store.repositories import trials as trials_repo
from fesdash.store.repositories.users import DuplicateError

router = APIRouter(prefix="/participants", tags=["participants"])
NOT_FOUND = {404: {"description": "no such participant"}}


def _out(row: Participant) -> ParticipantOut:
    out = ParticipantOut.model_validate(row)
    out.has_identity = row.identity is not None
    return out


def _get(db, participant_id: int) -> Participant:  # noqa: ANN001
    row = participants.get_participant(db, participant_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no participant {participant_id}")
    return row


@router.get("", response_model=Page[ParticipantOut])
def list_participants(user: CurrentUser, db: SessionDep,
                      search: Annotated[str | None, Query(max_length=64)] = None,
                      limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                      offset: Offset = 0) -> dict:
    rows, total = participants.list_participants(db, search=search, limit=limit, offset=offset)
    return {"items": [_out(r) for r in rows], "total": total, "limit": limit, "offset": offset}


@router.post("", response_model=ParticipantOut, status_code=201,
             responses={409: {"description": "code taken"}})
def create_participant(body: ParticipantIn, user: CurrentUser, request: Request,
                       db: SessionDep) -> ParticipantOut:
    fields = body.model_dump(exclude={"identity", "code"})
    try:
        row = participants.create_participant(db, body.code, identity=body.identity.model_dump()
                                              if body.identity else None, **fields)
    except DuplicateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, f"code: {exc}") from None
    audit.record(db, "participant_created", user=user, target=f"participant:{row.id}",
                 details={"code": row.code}, ip=client_ip(request))
    db.commit()
    return _out(row)


@router.get("/{participant_id}", response_model=ParticipantOut, responses=NOT_FOUND)
def get_participant(participant_id: PathId, user: CurrentUser, db: SessionDep) -> ParticipantOut:
    return _out(_get(db, participant_id))


@router.patch("/{participant_id}", response_model=ParticipantOut,
              responses={**NOT_FOUND, 409: {"description": "code taken"}})
def update_participant(participant_id: PathId, body: ParticipantPatch, user: CurrentUser, request: Request,
                       db: SessionDep) -> ParticipantOut:
    row = _get(db, participant_id)
    changes = body.model_dump(exclude_unset=True, exclude={"identity"})
    if changes.get("code") is None:
        changes.pop("code", None)
    if "notes" in changes and changes["notes"] is None:
        changes["notes"] = ""
    try:
        diff = participants.update_participant(db, row, changes,
                                               body.identity.model_dump(exclude_unset=True)
                                               if body.identity else None)
    except DuplicateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, f"code: {exc}") from None
    if diff:
        audit.record(db, "participant_changed", user=user, target=f"participant:{row.id}",
                     details=jsonable(diff), ip=client_ip(request))
    db.commit()
    return _out(row)


@router.get("/{participant_id}/models", response_model=list[ModelOut], responses=NOT_FOUND)
def model_history(participant_id: PathId, user: CurrentUser, db: SessionDep) -> list:
    """The participant's identified models, oldest first (version 1, 2, ...)."""
    _get(db, participant_id)
    return participants.list_models(db, participant_id)


@router.get("/{participant_id}/export", responses={**NOT_FOUND, 200: {"content": {"application/json": {}}}})
def export_participant(participant_id: PathId, user: CurrentUser, request: Request,
                       db: SessionDep) -> JSONResponse:
    """Everything kept about the participant, identity data and every sample included, as one JSON file."""
    row = _get(db, participant_id)
    sessions, _ = sessions_repo.list_sessions(db, participant_id=participant_id, limit=100_000)
    out_sessions = []
    for s in sorted(sessions, key=lambda s: s.id):
        trials, _ = trials_repo.list_trials(db, session_id=s.id, limit=100_000)
        out_trials = []
        for t in sorted(trials, key=lambda t: t.id):
            samples = trials_repo.read_samples(db, t.id)
            out_trials.append({
                "id": t.id, "kind": t.kind, "status": t.status, "parameters": t.parameters, "model": t.model,
                "metrics": t.metrics, "result": t.result, "reason": t.reason, "notes": t.notes,
                "pain_rating": t.pain_rating, "started_at": t.started_at.isoformat(),
                "ended_at": t.ended_at.isoformat() if t.ended_at else None,
                "events": [{"kind": e.kind, "t_s": e.t_s, "reason": e.reason, "data": e.data}
                           for e in trials_repo.list_events(db, t.id)],
                "samples": {k: v.tolist() for k, v in samples.items()}})
        out_sessions.append({"id": s.id, "device": s.device, "virtual_participant": s.virtual_participant,
                             "status": s.status, "checklist": s.checklist, "limits": s.limits,
                             "tolerated_max": s.tolerated_max, "notes": s.notes,
                             "created_at": s.created_at.isoformat(),
                             "closed_at": s.closed_at.isoformat() if s.closed_at else None,
                             "trials": out_trials})
    identity = row.identity
    body = {"participant": _out(row).model_dump(mode="json"),
            "identity": {"full_name": identity.full_name, "contact": identity.contact} if identity else None,
            "models": [ModelOut.model_validate(m).model_dump(mode="json")
                       for m in participants.list_models(db, participant_id)],
            "sessions": out_sessions}
    audit.record(db, "participant_exported", user=user, target=f"participant:{row.id}",
                 details={"code": row.code}, ip=client_ip(request))
    db.commit()
    return JSONResponse(jsonable(body), headers={
        "Content-Disposition": f'attachment; filename="participant-{row.code}.json"'})


@router.delete("/{participant_id}", status_code=204, response_class=Response,
               responses={**NOT_FOUND, 409: {"description": "a session of theirs is open on the station"}})
def delete_participant(participant_id: PathId, admin: AdminUser, ctx: ContextDep, request: Request,
                       db: SessionDep) -> Response:
    """Delete the participant and all of their data (sessions, trials, samples, models, identity)."""
    row = _get(db, participant_id)
    open_sessions, n_open = sessions_repo.list_sessions(db, participant_id=participant_id, status="open")
    if n_open:
        raise HTTPException(status.HTTP_409_CONFLICT, f"session {open_sessions[0].id} of this participant is "
                            "open; close it before deleting the participant")
    code = row.code
    participants.delete_participant(db, row)
    audit.record(db, "participant_deleted", user=admin, target=f"participant:{participant_id}",
                 details={"code": code}, ip=client_ip(request))
    db.commit()
    return Response(status_code=204)
