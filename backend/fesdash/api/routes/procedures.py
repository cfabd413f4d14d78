"""The session's procedures, each answering ``202 {"trial_id"}``; the trial is then readable at
``GET /api/trials/{id}``. The station checks the safety preconditions (checklist, max-voltage test, model,
reference within ``f_max``, one procedure at a time) and its refusals come back as 409/422 with its
sentence."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from starlette.concurrency import run_in_threadpool

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.routes.sessions import get_session_row, require_active
from fesdash.api.schemas.common import PathId, TrialAccepted
from fesdash.api.schemas.sessions import ControllerIn, IdentificationIn, MaxVoltageTestIn, TrackingIn
from fesdash.api.station_calls import call, station_status
from fesdash.store.repositories import audit, participants
from fesdash.store.repositories import trials as trials_repo

router = APIRouter(prefix="/sessions", tags=["procedures"])
ERRORS = {404: {"description": "no such session"},
          409: {"description": "station busy, e-stop latched or a precondition missing"},
          422: {"description": "invalid request"}}


def _start(ctx, db, request: Request, user, session_id: int, kind: str, parameters: dict,  # noqa: ANN001
           model: dict | None, command) -> TrialAccepted:  # noqa: ANN001
    """The trial is stored (and committed) before the station is asked, so that whatever the station
    runs has its trial in the store; it is never deleted (docs/safety.md, "No stimulation goes
    unrecorded"). A refusal settles it as ``refused`` with the station's sentence; when the station does
    not answer in time the trial stays ``running`` and the station's own event (``procedure_started``,
    or ``procedure_refused`` for a command that arrived after its deadline) settles it."""
    row = get_session_row(db, session_id, open_only=True)
    require_active(ctx, row)
    with ctx.station_lock:
        trial = trials_repo.create_trial(db, row.id, kind, parameters, user.id, model=model)
        db.commit()
        try:
            call(ctx, lambda st: command(st, trial.id))
        except HTTPException as exc:
            if exc.status_code != status.HTTP_504_GATEWAY_TIMEOUT:   # the station will not run it
                db.refresh(trial)
                if trial.status == "running":
                    trials_repo.finish_trial(db, trial, "refused", reason=str(exc.detail))
                    db.commit()
            raise
    audit.record(db, "procedure_requested", user=user, target=f"trial:{trial.id}",
                 details={"kind": kind, "session_id": row.id,
                          "parameters": parameters}, ip=client_ip(request))
    db.commit()
    return TrialAccepted(trial_id=trial.id)


@router.post("/{session_id}/max-voltage-test", response_model=TrialAccepted, status_code=202,
             responses=ERRORS)
def max_voltage_test(session_id: PathId, user: CurrentUser, ctx: ContextDep, request: Request, db: SessionDep,
                     body: MaxVoltageTestIn | None = None) -> TrialAccepted:
    """The staircase from ``start`` in steps of ``step`` held ``step_duration_s`` each up to ``ceiling``
    (all optional; the station's safe defaults otherwise)."""
    params = (body or MaxVoltageTestIn()).model_dump(exclude_none=True)
    return _start(ctx, db, request, user, session_id, "max_voltage_test", params, None,
                  lambda st, tid: st.start_max_voltage_test(tid, **params))


@router.post("/{session_id}/max-voltage-test/tolerance", response_model=TrialAccepted, status_code=202,
             responses=ERRORS)
def mark_tolerance(session_id: PathId, user: CurrentUser, ctx: ContextDep, request: Request,
                   db: SessionDep) -> TrialAccepted:
    """The participant asks to stop: the tolerated maximum is the last level held before now."""
    row = get_session_row(db, session_id, open_only=True)
    require_active(ctx, row)
    st = station_status(ctx) or {}
    proc = st.get("procedure") or {}
    call(ctx, lambda s: s.mark_tolerance())
    trial_id = int(proc["trial_id"]) if proc.get("trial_id") is not None else None
    audit.record(db, "tolerance_marked", user=user, target=f"trial:{trial_id}", ip=client_ip(request))
    db.commit()
    return TrialAccepted(trial_id=trial_id)


@router.post("/{session_id}/identification", response_model=TrialAccepted, status_code=202, responses=ERRORS)
def identification(session_id: PathId, user: CurrentUser, ctx: ContextDep, request: Request, db: SessionDep,
                   body: IdentificationIn | None = None) -> TrialAccepted:
    """The identification experiment within the tolerated maximum; the fit runs in the worker pool when
    it ends and the trial becomes ``completed`` with the model (``irc``: re-fit the IRC only, keeping the
    participant's last LAD and tau)."""
    body = body or IdentificationIn()
    row = get_session_row(db, session_id, open_only=True)
    previous = None
    if body.mode == "irc":
        models = participants.list_models(db, row.participant_id)
        if not models:
            raise HTTPException(status.HTTP_409_CONFLICT, "mode: the quick (irc) identification needs an "
                                "earlier model of this participant; run the full identification first")
        previous = models[-1].model
    return _start(ctx, db, request, user, session_id, "identification", {"mode": body.mode}, previous,
                  lambda st, tid: st.start_identification(tid, body.mode, previous))


def _controller(body: TrackingIn) -> tuple[str, dict[str, Any]]:
    if isinstance(body.controller, ControllerIn):
        return body.controller.name, dict(body.controller.parameters)
    return body.controller, {}


@router.post("/{session_id}/tracking", response_model=TrialAccepted, status_code=202, responses=ERRORS)
async def tracking(session_id: PathId, body: TrackingIn, user: CurrentUser, ctx: ContextDep, request: Request,
                   db: SessionDep) -> TrialAccepted:
    """A tracking trial: the controller designed for this session's identified model (the station's
    design procedure, in the worker pool), overridden by any ``parameters`` given; then the reference for
    ``duration_s``."""
    from fesdash.api.routes.design import check_controller
    from fesdash.science.controllers import make_controller
    from fesdash.science.references import reference_from_json

    name, overrides = _controller(body)
    check_controller(name, overrides, ctx.settings.control_period_s)
    try:
        reference = reference_from_json(body.reference).to_json()
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"reference: {exc}") from None
    row = await run_in_threadpool(get_session_row, db, session_id, open_only=True)
    model_row = await run_in_threadpool(participants.latest_session_model, db, row.id)
    if model_row is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "no identified model in this session: run the "
                            "max-voltage test and the identification first")
    period_s = ctx.settings.control_period_s
    try:
        designed = await asyncio.wrap_future(ctx.design(model_row.id, model_row.model, name,
                                                        row.tolerated_max))
        parameters = {**designed, **overrides}
        make_controller(name, period_s, parameters)  # refuses a bad parameter, naming it
    except (ValueError, TypeError) as exc:
        raise HTTPException(422, f"controller: {exc}") from None
    params = {"controller": name, "parameters": parameters, "reference": reference,
              "duration_s": body.duration_s, "model_id": model_row.id}
    return await run_in_threadpool(
        _start, ctx, db, request, user, session_id, "tracking", params, model_row.model,
        lambda st, tid: st.start_tracking(tid, name, parameters, reference, body.duration_s, model_row.model))


def _current_trial(ctx) -> int | None:  # noqa: ANN001
    proc = (station_status(ctx) or {}).get("procedure") or {}
    return int(proc["trial_id"]) if proc.get("trial_id") is not None else None


@router.post("/{session_id}/participant-stop", response_model=TrialAccepted, status_code=202,
             responses=ERRORS)
def participant_stop(session_id: PathId, user: CurrentUser, ctx: ContextDep, request: Request,
                     db: SessionDep) -> TrialAccepted:
    """The participant asks to stop: ramp down at once (in the max-voltage test it marks the tolerance)."""
    row = get_session_row(db, session_id, open_only=True)
    require_active(ctx, row)
    trial_id = _current_trial(ctx)
    call(ctx, lambda st: st.participant_stop())
    audit.record(db, "participant_stop", user=user, target=f"trial:{trial_id}", ip=client_ip(request))
    db.commit()
    return TrialAccepted(trial_id=trial_id)


@router.post("/{session_id}/stop", response_model=TrialAccepted, status_code=202, responses=ERRORS)
def stop(session_id: PathId, user: CurrentUser, ctx: ContextDep, request: Request,
         db: SessionDep) -> TrialAccepted:
    """The clinician stops the procedure: ramp down to zero within about a second; the trial is aborted."""
    row = get_session_row(db, session_id, open_only=True)
    require_active(ctx, row)
    trial_id = _current_trial(ctx)
    call(ctx, lambda st: st.stop())
    audit.record(db, "stop", user=user, target=f"trial:{trial_id}", ip=client_ip(request))
    db.commit()
    return TrialAccepted(trial_id=trial_id)
