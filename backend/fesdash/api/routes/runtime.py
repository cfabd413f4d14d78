"""``GET /api/runtime``: the station's state (idle / stimulating / fault / estop, intensity, SIMULATED or
REAL), loop timing, and the web side's recorder and live-stream counters; ``POST /api/runtime/clear-fault``
(a clinician, audited) leaves a fault whose cause is gone without an e-stop."""

from __future__ import annotations

from fastapi import APIRouter, Request

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.hub import jsonable
from fesdash.api.station_calls import call, station_status
from fesdash.store.repositories import audit

router = APIRouter(tags=["runtime"])


@router.get("/runtime")
def get_runtime(user: CurrentUser, ctx: ContextDep) -> dict:
    status = station_status(ctx)
    rec = ctx.recorder
    return jsonable({
        "station": status,
        "state": (status or {}).get("state", "fault"),
        "running": status is not None,
        "error": None if status is not None else (ctx.station_error or "the control process is not running"),
        "devices": "virtual" if ctx.settings.devices_are_virtual else "serial",
        "virtual_speed": ctx.settings.virtual_speed,
        "control_period_s": ctx.settings.control_period_s,
        "recorder": {"chunks_written": rec.chunks_written, "samples_written": rec.samples_written,
                     "errors": rec.errors},
        "live_clients": ctx.hub.client_count,
        "fits_running": ctx.events.fits_running,
    })


@router.post("/runtime/clear-fault",
             responses={409: {"description": "no fault, or its cause is still present"}})
def clear_fault(user: CurrentUser, ctx: ContextDep, request: Request, db: SessionDep) -> dict:
    """Clear a latched fault once its cause is gone (the station checks; 409 with the cause otherwise).
    Never releases an e-stop, and stimulation does not restart: a procedure has to be started again."""
    status = station_status(ctx) or {}
    reason = status.get("fault_reason")
    result = call(ctx, lambda st: st.clear_fault(user.username))
    audit.record(db, "fault_cleared", user=user, details={"fault": reason}, ip=client_ip(request))
    db.commit()
    return {"state": result.get("state", "idle") if isinstance(result, dict) else "idle"}
