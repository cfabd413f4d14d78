"""``POST /api/estop`` (no credentials, no CSRF token: stopping is always safe, DESIGN.md section 3) and
``POST /api/estop/release`` (a logged-in clinician)."""

from __future__ import annotations

import threading
import time

from fastapi import APIRouter, BackgroundTasks, Body, HTTPException, Request, status
from pydantic import BaseModel, Field

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.station_calls import call
from fesdash.runtime.events import StationRefused
from fesdash.store.repositories import audit

router = APIRouter(tags=["estop"])
#: The e-stop is audited at most once per source and address in this interval (what it does is never
#: limited: every request reaches the station).
AUDIT_INTERVAL_S = 1.0
_last_audit: dict[tuple[str, str], float] = {}
_audit_lock = threading.Lock()


class EstopIn(BaseModel):
    source: str = Field(default="api", max_length=64)


class EstopOut(BaseModel):
    state: str
    detail: str


@router.post("/estop", response_model=EstopOut, responses={503: {"description": "no control process"}})
async def estop(request: Request, ctx: ContextDep, background: BackgroundTasks,
                body: EstopIn | None = Body(default=None)) -> EstopOut:  # noqa: B008
    """Emergency stop: zero on the next tick, latched until a clinician releases it.

    ``async`` on purpose: it runs on the event loop itself, so a worker pool kept busy by other requests
    (controller designs, exports) cannot make it wait; ``station.estop`` never blocks. The audit record is
    written after the answer, off the event loop, and a busy database cannot delay or fail the stop.
    """
    source = (body or EstopIn()).source or "api"
    station = ctx.station
    if station is None:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            "the station's control process is not running: nothing is being stimulated "
                            "by fesdash; use the stimulator's own emergency switch")
    answer = station.estop(source)  # never blocks, never needs the database
    if isinstance(answer, dict) and answer.get("accepted") is False:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            f"{answer.get('reason') or 'the control process is not running'} Nothing is "
                            "stimulated by fesdash without it; use the stimulator's own emergency switch.")
    key, now = (source, client_ip(request)), time.monotonic()
    with _audit_lock:
        due = now - _last_audit.get(key, -AUDIT_INTERVAL_S) >= AUDIT_INTERVAL_S
        if due:
            _last_audit[key] = now
    if due:
        background.add_task(_audit_estop, ctx, source, client_ip(request))
    return EstopOut(state="estop", detail="emergency stop latched; a clinician must release it")


def _audit_estop(ctx, source: str, ip: str | None) -> None:
    try:
        with ctx.session_factory() as db:
            audit.record(db, "estop_requested", details={"source": source}, ip=ip)
            db.commit()
    except Exception:  # the stop has been sent; a busy database must not turn it into an error
        pass


@router.post("/estop/release", responses={409: {"description": "the cause of a fault is still present"}})
def release(user: CurrentUser, ctx: ContextDep, request: Request, db: SessionDep) -> dict:
    """Release the emergency stop (or a fault whose cause is gone). Stimulation does not restart."""
    try:
        result = call(ctx, lambda st: st.release_estop(user.username))
    except StationRefused as exc:  # pragma: no cover - call() maps it already
        raise HTTPException(409, exc.reason) from None
    audit.record(db, "estop_release_requested", user=user, ip=client_ip(request))
    db.commit()
    return {"state": (result or {}).get("state", "idle") if isinstance(result, dict) else "idle"}
