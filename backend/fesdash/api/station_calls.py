"""Calls into the station client from request handlers: refusals become HTTP errors with the station's
sentence, a missing control process becomes 503."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import HTTPException, status

from fesdash.api.context import AppContext
from fesdash.runtime.events import StationRefused


def require_station(ctx: AppContext) -> Any:
    if ctx.station is None:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            ctx.station_error or "the station's control process is not running")
    return ctx.station


def call(ctx: AppContext, fn: Callable[[Any], Any]) -> Any:
    station = require_station(ctx)
    if not getattr(station, "alive", True):
        restart_station(ctx)
    try:
        return fn(station)
    except StationRefused as exc:
        raise HTTPException(exc.code if exc.code in (409, 422, 503, 504) else 409, exc.reason) from None
    except (TimeoutError, BrokenPipeError, EOFError, ConnectionError) as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            f"the station's control process does not answer ({type(exc).__name__}); "
                            "it is being restarted or has faulted") from None


def restart_station(ctx: AppContext) -> None:
    """The control process died: the station is faulted (status says so) and refuses procedures until a
    new one runs. The next command restarts it; the open session is gone with the old process."""
    with ctx.station_lock:
        station = ctx.station
        if station is None or station.alive:
            return
        try:
            station.restart()
            with ctx.session_factory() as db:  # the sessions of the old process are gone with it
                from fesdash.store.repositories import sessions as sessions_repo

                sessions_repo.close_open_sessions(db)
                db.commit()
        except Exception as exc:
            raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                                f"the control process had stopped and could not be restarted: {exc}"
                                ) from None
    raise HTTPException(status.HTTP_409_CONFLICT,
                        "The control process had stopped (the station was faulted); "
                        "it has been restarted: open the session again.")


def station_status(ctx: AppContext) -> dict | None:
    station = ctx.station
    if station is None:
        return None
    try:
        return station.status()
    except Exception:
        return None


def active_session_id(ctx: AppContext) -> int | None:
    st = station_status(ctx)
    sid = st.get("session_id") if st else None
    return int(sid) if sid is not None else None


def session_limits(ctx: AppContext, session_id: int) -> dict | None:
    """The limits the safety gate applies now to ``session_id`` (None when it is not open on the station):
    what the session shows is what the gate applies."""
    st = station_status(ctx)
    if not st or st.get("session_id") is None or int(st["session_id"]) != session_id:
        return None
    limits = st.get("limits") or {}
    return {key: limits.get(key) for key in SESSION_LIMIT_KEYS}


#: The limits a clinician sets on a session (``POST /api/sessions/{id}/limits``).
SESSION_LIMIT_KEYS = ("clinician_cap", "force_cap_n", "max_stimulation_s", "electrode_area_cm2")
