"""``POST /api/simulate`` and ``POST /api/tune``: design tools on a session's identified model (or a model
given as JSON), for the tuning preview; they run in the worker pool, never touching the participant."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, HTTPException, status
from starlette.concurrency import run_in_threadpool

from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.schemas.design import SimulateIn, SimulateOut, TuneIn, TuneOut
from fesdash.api.schemas.sessions import ControllerIn
from fesdash.store.repositories import participants

router = APIRouter(tags=["design"])
ERRORS = {404: {"description": "no such session"}, 409: {"description": "no identified model"},
          422: {"description": "invalid model, controller or reference"}}


def _model(db, body) -> dict:  # noqa: ANN001
    from fesdash.science.model import HammersteinModel

    if body.model is not None:
        try:
            HammersteinModel.from_json(body.model)
        except (ValueError, TypeError, KeyError) as exc:
            raise HTTPException(422, f"model: {exc}") from None
        return body.model
    from fesdash.store.repositories import sessions as sessions_repo

    if sessions_repo.get_session(db, body.session_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session_id: no session {body.session_id}")
    row = participants.latest_session_model(db, body.session_id)
    if row is None:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"session {body.session_id} has no identified model yet")
    return row.model


@router.post("/simulate", response_model=SimulateOut, responses=ERRORS)
async def simulate(body: SimulateIn, user: CurrentUser, ctx: ContextDep, db: SessionDep) -> dict:
    """The model simulated (noiseless) with the controller, designed by the station's procedure and
    overridden by any ``parameters``, on the reference: arrays and the error statistics."""
    from fesdash.api.workers import simulate as run_simulation
    from fesdash.science.controllers import CONTROLLER_NAMES
    from fesdash.science.references import reference_from_json

    model = await run_in_threadpool(_model, db, body)
    if isinstance(body.controller, ControllerIn):
        name, overrides = body.controller.name, body.controller.parameters
    else:
        name, overrides = body.controller, {}
    if name not in CONTROLLER_NAMES:
        raise HTTPException(422, f"controller: unknown name {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    try:
        reference_from_json(body.reference)
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"reference: {exc}") from None
    future = ctx.pool.submit(run_simulation, model, name, overrides, body.reference, body.duration_s,
                             ctx.settings.control_period_s, body.seed)
    try:
        return await asyncio.wrap_future(future)
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"controller: {exc}") from None


@router.post("/tune", response_model=TuneOut, responses=ERRORS)
async def tune(body: TuneIn, user: CurrentUser, ctx: ContextDep, db: SessionDep) -> TuneOut:
    """The parameters the station's design procedure chooses for ``controller`` on the model."""
    from fesdash.api.workers import tune_parameters
    from fesdash.science.controllers import CONTROLLER_NAMES

    if body.controller not in CONTROLLER_NAMES:
        raise HTTPException(422, f"controller: unknown name {body.controller!r} "
                            f"(known: {', '.join(CONTROLLER_NAMES)})")
    model = await run_in_threadpool(_model, db, body)
    future = ctx.pool.submit(tune_parameters, body.controller, model, ctx.settings.control_period_s)
    try:
        params = await asyncio.wrap_future(future)
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"model: {exc}") from None
    return TuneOut(controller=body.controller, parameters=params)
