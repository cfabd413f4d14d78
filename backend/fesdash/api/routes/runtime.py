"""``GET /api/runtime``: the station's state (idle / stimulating / fault / estop, intensity, SIMULATED or
REAL), loop timing, and the web side's recorder and live-stream counters."""

from __future__ import annotations

from fastapi import APIRouter

from fesdash.api.deps import ContextDep, CurrentUser
from fesdash.api.hub import jsonable
from fesdash.api.station_calls import station_status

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
