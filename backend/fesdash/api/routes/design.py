"""``POST /api/simulate`` and ``POST /api/tune``: design tools on a session's identified model (or a model
given as JSON), for the tuning preview; they run in the worker pool and never touch the participant. For
a session's model the design is the station's, cached: the tracking trial then uses the same parameters."""

from __future__ import annotations

import asyncio
from concurrent.futures import Future
from dataclasses import dataclass

from fastapi import APIRouter, HTTPException, status
from starlette.concurrency import run_in_threadpool

from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.schemas.design import SimulateIn, SimulateOut, TuneIn, TuneOut
from fesdash.api.schemas.sessions import ControllerIn
from fesdash.store.repositories import participants
from fesdash.store.repositories import sessions as sessions_repo

router = APIRouter(tags=["design"])
ERRORS = {404: {"description": "no such session"}, 409: {"description": "no identified model"},
          422: {"description": "invalid model, controller or reference"}}


@dataclass
class _Source:
    model: dict
    model_id: int | None
    tolerated_max: float | None


def _source(db, body) -> _Source:  # noqa: ANN001
    from fesdash.science.model import HammersteinModel

    if body.model is not None:
        try:
            HammersteinModel.from_json(body.model)
        except (ValueError, TypeError, KeyError) as exc:
            raise HTTPException(422, f"model: {exc}") from None
        return _Source(body.model, None, None)
    session = sessions_repo.get_session(db, body.session_id)
    if session is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session_id: no session {body.session_id}")
    row = participants.latest_session_model(db, body.session_id)
    if row is None:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"session {body.session_id} has no identified model yet")
    return _Source(row.model, row.id, session.tolerated_max)


def _design(ctx, source: _Source, controller: str) -> Future:  # noqa: ANN001
    if source.model_id is not None:
        return ctx.design(source.model_id, source.model, controller, source.tolerated_max)
    from fesdash.api.workers import tune_parameters

    return ctx.pool.submit(tune_parameters, controller, source.model, ctx.settings.control_period_s,
                           None, ctx.gate_slew_per_s())


def check_controller(name: str, overrides: dict, period_s: float) -> None:
    """Refuse an unknown controller or parameter before any (slow) design starts."""
    from fesdash.science.controllers import CONTROLLER_NAMES, make_controller

    if name not in CONTROLLER_NAMES:
        raise HTTPException(422, f"controller: unknown name {name!r} (known: {', '.join(CONTROLLER_NAMES)})")
    try:
        make_controller(name, period_s, overrides)
    except (ValueError, TypeError) as exc:
        raise HTTPException(422, f"controller: {exc}") from None


@router.post("/simulate", response_model=SimulateOut, responses=ERRORS)
async def simulate(body: SimulateIn, user: CurrentUser, ctx: ContextDep, db: SessionDep) -> dict:
    """The model simulated (noiseless) with the controller, designed by the station's procedure and
    overridden by any ``parameters``, on the reference: arrays and the error statistics."""
    from fesdash.api.workers import simulate as run_simulation
    from fesdash.science.references import reference_from_json

    if isinstance(body.controller, ControllerIn):
        name, overrides = body.controller.name, body.controller.parameters
    else:
        name, overrides = body.controller, {}
    check_controller(name, overrides, ctx.settings.control_period_s)
    try:
        reference_from_json(body.reference)
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"reference: {exc}") from None
    source = await run_in_threadpool(_source, db, body)
    try:
        designed = await asyncio.wrap_future(_design(ctx, source, name))
        future = ctx.pool.submit(run_simulation, source.model, name, overrides, body.reference,
                                 body.duration_s,
                                 ctx.settings.control_period_s, body.seed, designed, ctx.gate_slew_per_s())
        return await asyncio.wrap_future(future)
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"controller: {exc}") from None


@router.post("/tune", response_model=TuneOut, responses=ERRORS)
async def tune(body: TuneIn, user: CurrentUser, ctx: ContextDep, db: SessionDep) -> TuneOut:
    """The parameters the station's design procedure chooses for ``controller`` on the model."""
    check_controller(body.controller, {}, ctx.settings.control_period_s)
    source = await run_in_threadpool(_source, db, body)
    try:
        params = await asyncio.wrap_future(_design(ctx, source, body.controller))
    except (ValueError, TypeError, KeyError) as exc:
        raise HTTPException(422, f"model: {exc}") from None
    return TuneOut(controller=body.controller, parameters=params)
