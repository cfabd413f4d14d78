"""``/api/sessions``: open a clinical session on the station, its checklist, tare, limits, close."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Request, status

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.schemas.common import Offset, Page, PathId, QueryId
from fesdash.api.schemas.sessions import ChecklistIn, LimitsIn, SessionIn, SessionOut
from fesdash.api.station_calls import active_session_id, call, session_limits
from fesdash.store.models import ClinicalSession, utcnow
from fesdash.store.repositories import audit, participants
from fesdash.store.repositories import sessions as sessions_repo

router = APIRouter(prefix="/sessions", tags=["sessions"])
NOT_FOUND = {404: {"description": "no such session"}}
#: The checklist items a serial session must have ticked (DESIGN.md section 3).
REQUIRED_CHECKLIST = ("contraindications", "consent", "electrode_placement")


def session_out(db, ctx, row: ClinicalSession) -> SessionOut:  # noqa: ANN001
    out = SessionOut.model_validate(row)
    p = participants.get_participant(db, row.participant_id)
    out.participant_code = p.code if p else None
    model = participants.latest_session_model(db, row.id)
    if model is not None:
        out.model, out.model_id = model.model, model.id
    out.active = row.status == "open" and active_session_id(ctx) == row.id
    if out.active:
        live = session_limits(ctx, row.id)
        if live is not None:
            out.limits = live   # what the gate applies now, never a stale copy
    return out


def get_session_row(db, session_id: int, *, open_only: bool = False) -> ClinicalSession:  # noqa: ANN001
    row = sessions_repo.get_session(db, session_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no session {session_id}")
    if open_only and row.status != "open":
        raise HTTPException(status.HTTP_409_CONFLICT, f"session {session_id} is closed")
    return row


def require_active(ctx, row: ClinicalSession) -> None:  # noqa: ANN001
    if row.status != "open":
        raise HTTPException(status.HTTP_409_CONFLICT, f"session {row.id} is closed")
    if active_session_id(ctx) != row.id:
        raise HTTPException(status.HTTP_409_CONFLICT, f"session {row.id} is not the one open on the station")


def _virtual_participant(ctx, value: str | dict | None) -> dict:  # noqa: ANN001
    from fesdash.devices.participants import load_participant, preset_names

    if value is None:
        value = ctx.settings.virtual_participant
        source = value
    elif isinstance(value, str):
        if value not in preset_names():  # the API takes preset names, never paths on the server
            raise HTTPException(422, f"virtual_participant: no preset named {value!r} "
                                f"(presets: {', '.join(preset_names())}); or send the JSON object")
        source = value
    else:
        source = value
    try:
        return load_participant(source).to_json()
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise HTTPException(422, f"virtual_participant: {exc}") from None


@router.get("", response_model=Page[SessionOut])
def list_sessions(user: CurrentUser, ctx: ContextDep, db: SessionDep,
                  participant_id: QueryId = None,
                  status_: Annotated[Literal["open", "closed"] | None, Query(alias="status")] = None,
                  limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                  offset: Offset = 0) -> dict:
    rows, total = sessions_repo.list_sessions(db, participant_id=participant_id, status=status_, limit=limit,
                                              offset=offset)
    return {"items": [session_out(db, ctx, r) for r in rows], "total": total, "limit": limit,
            "offset": offset}


@router.post("", response_model=SessionOut, status_code=201,
             responses={404: {"description": "no such participant"},
                        409: {"description": "station busy or no serial devices"}})
def open_session(body: SessionIn, user: CurrentUser, ctx: ContextDep, request: Request,
                 db: SessionDep) -> SessionOut:
    """Open a session on the station for a participant, on the virtual participant or the serial devices.
    A session left open on the station (with nothing running) is closed first."""
    participant = participants.get_participant(db, body.participant_id)
    if participant is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND,
                            f"participant_id: no participant {body.participant_id}")
    if body.device == "serial":
        if ctx.settings.devices_are_virtual:
            raise HTTPException(status.HTTP_409_CONFLICT, "device: this station has no serial devices "
                                "configured (FESDASH_STIMULATOR / FESDASH_FORCE_SENSOR); use 'virtual'")
        if body.virtual_participant is not None:
            raise HTTPException(422, "virtual_participant: only for device 'virtual'")
        spec = None
    else:
        spec = _virtual_participant(ctx, body.virtual_participant)
    with ctx.station_lock:
        previous = active_session_id(ctx)
        row = sessions_repo.create_session(db, participant.id, body.device, spec, user.id, body.notes)
        db.commit()
        try:
            call(ctx, lambda st: st.open_session(row.id, body.device, spec))
        except HTTPException as exc:
            # Refused: the station did not open it. Not answered in time: it may have, and its status
            # (``active``) says so; the row stays, so that what the station runs has its session.
            if exc.status_code != status.HTTP_504_GATEWAY_TIMEOUT:
                db.delete(row)
                db.commit()
            raise
        if previous is not None and previous != row.id:
            old = sessions_repo.get_session(db, previous)
            if old is not None and old.status == "open":
                old.status, old.closed_at = "closed", utcnow()
    audit.record(db, "session_opened", user=user, target=f"session:{row.id}",
                 details={"participant": participant.code, "device": body.device}, ip=client_ip(request))
    db.commit()
    return session_out(db, ctx, row)


@router.get("/{session_id}", response_model=SessionOut, responses=NOT_FOUND)
def get_session(session_id: PathId, user: CurrentUser, ctx: ContextDep, db: SessionDep) -> SessionOut:
    return session_out(db, ctx, get_session_row(db, session_id))


@router.post("/{session_id}/checklist", response_model=SessionOut,
             responses={**NOT_FOUND, 409: {"description": "not the active session"},
                        422: {"description": "an item is not confirmed"}})
def confirm_checklist(session_id: PathId, body: ChecklistIn, user: CurrentUser, ctx: ContextDep,
                      request: Request,
                      db: SessionDep) -> SessionOut:
    """Confirm the checklist (contraindications, consent, electrode placement): required before any
    stimulation on serial devices."""
    row = get_session_row(db, session_id, open_only=True)
    if not body.confirmed:
        raise HTTPException(422, "confirmed: must be true to confirm the checklist")
    missing = [k for k in REQUIRED_CHECKLIST if not body.items.get(k, False)] if row.device == "serial" else \
        [k for k, v in body.items.items() if not v]
    if missing:
        raise HTTPException(422, f"items: not confirmed: {', '.join(missing)}")
    require_active(ctx, row)
    call(ctx, lambda st: st.confirm_checklist())
    row.checklist = {"confirmed": True, "items": body.items, "by": user.username}
    row.checklist_confirmed_at = utcnow()
    audit.record(db, "checklist_confirmed", user=user, target=f"session:{row.id}", details=body.items,
                 ip=client_ip(request))
    db.commit()
    return session_out(db, ctx, row)


@router.post("/{session_id}/tare", responses={**NOT_FOUND, 409: {"description": "stimulating or not active"}})
def tare(session_id: PathId, user: CurrentUser, ctx: ContextDep, db: SessionDep) -> dict:
    """Take the sensor's present reading (at rest) as zero."""
    row = get_session_row(db, session_id, open_only=True)
    require_active(ctx, row)
    call(ctx, lambda st: st.tare())
    return {"detail": "the force sensor was tared"}


@router.post("/{session_id}/limits", response_model=SessionOut,
             responses={**NOT_FOUND, 409: {"description": "not the active session"}})
def set_limits(session_id: PathId, body: LimitsIn, user: CurrentUser, ctx: ContextDep, request: Request,
               db: SessionDep) -> SessionOut:
    """Set the clinician's cap (device units), the force cap (N) and the maximum stimulation time (s).
    A field sent as null removes that limit; a field left out is unchanged."""
    row = get_session_row(db, session_id, open_only=True)
    require_active(ctx, row)
    changes = body.model_dump(exclude_unset=True)
    if changes:
        call(ctx, lambda st: st.set_limits(**changes))
        row.limits = session_limits(ctx, row.id) or {**(row.limits or {}), **changes}
        audit.record(db, "limits_changed", user=user, target=f"session:{row.id}", details=changes,
                     ip=client_ip(request))
        db.commit()
    return session_out(db, ctx, row)


@router.post("/{session_id}/close", response_model=SessionOut,
             responses={**NOT_FOUND, 409: {"description": "a procedure is running"}})
def close_session(session_id: PathId, user: CurrentUser, ctx: ContextDep, request: Request,
                  db: SessionDep) -> SessionOut:
    row = get_session_row(db, session_id)
    if row.status == "closed":
        return session_out(db, ctx, row)
    if active_session_id(ctx) == row.id:
        call(ctx, lambda st: st.close_session())
    row.status, row.closed_at = "closed", utcnow()
    audit.record(db, "session_closed", user=user, target=f"session:{row.id}", ip=client_ip(request))
    db.commit()
    return session_out(db, ctx, row)
