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
    try:
        return fn(station)
    except StationRefused as exc:
        raise HTTPException(exc.code if exc.code in (409, 422) else 409, exc.reason) from None
    except (TimeoutError, BrokenPipeError, EOFError, ConnectionError) as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            f"the station's control process does not answer ({type(exc).__name__}); "
                            "it is being restarted or has faulted") from None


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
