"""The FastAPI application factory: the composition root (DESIGN.md section 1).

The lifespan builds the ``AppContext`` (store, recorder, live hub, worker pool) and starts the station's
control process with the recorder and the hub as its sinks; on any exit it shuts the station down first
(stimulation to zero). One uvicorn worker only (DESIGN.md section 2).
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.body_limit import RequestBodyLimitMiddleware

from fesdash import __version__
from fesdash.api.context import AppContext, StationFactory, limit_numeric_threads
from fesdash.api.routes import (
    audit,
    auth,
    design,
    estop,
    health,
    live,
    participants,
    procedures,
    runtime,
    sessions,
    trials,
    users,
)
from fesdash.api.routes.estop import EstopFastPath
from fesdash.api.schemas.common import validation_error_handler
from fesdash.api.security_headers import SecurityHeadersMiddleware
from fesdash.config import Settings, load_settings

#: The repository's frontend/ next to backend/ (overridden by FESDASH_FRONTEND_DIR).
DEFAULT_FRONTEND_DIR = Path(__file__).resolve().parents[3] / "frontend"


def plotly_js_path() -> Path:
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def control_config(settings: Settings) -> Any:
    """The control process's configuration from the settings (devices, period, virtual speed)."""
    from fesdash.runtime.latch import estop_socket_path
    from fesdash.runtime.process import ControlConfig

    return ControlConfig(period_s=settings.control_period_s, speed=settings.virtual_speed,
                         settings={"stimulator": settings.stimulator, "force_sensor": settings.force_sensor,
                                   "virtual_participant": settings.virtual_participant,
                                   "virtual_speed": settings.virtual_speed},
                         state_dir=str(settings.data_dir.resolve()),
                         estop_socket=estop_socket_path(settings.data_dir))


def default_station_factory(settings: Settings, sinks: list[Any]) -> Any:
    """The control process of the runtime (``StationClient``, spawned), with the recorder and the hub as
    its sinks."""
    from fesdash.runtime.station import StationClient

    return StationClient(control_config(settings), sinks=sinks).start()


def create_app(settings: Settings | None = None, *, station_factory: StationFactory | None = None,
               context: AppContext | None = None, start_station: bool = True) -> FastAPI:
    settings = settings or load_settings()
    limit_numeric_threads()
    factory = station_factory if station_factory is not None else (
        default_station_factory if start_station else None)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        ctx = app.state.context
        ctx.hub.bind(asyncio.get_running_loop())
        await asyncio.to_thread(ctx.start)
        try:
            yield
        finally:
            ctx.hub.unbind()
            await asyncio.to_thread(ctx.stop)

    # No /docs or /redoc: FastAPI's pages load Swagger UI and ReDoc from a CDN, which the dashboard never
    # does (and its Content-Security-Policy refuses). The schema itself is served: /api/openapi.json.
    app = FastAPI(title="fesdash", version=__version__, docs_url=None, redoc_url=None,
                  openapi_url="/api/openapi.json",
                  lifespan=lifespan,
                  description="FES force-tracking sessions (DESIGN.md section 5). Authenticate with the "
                              "session cookie from POST /api/auth/login (plus the X-CSRF-Token header on "
                              "state-changing requests) or with Authorization: Bearer <token>.")
    app.state.settings = settings
    app.state.context = context or AppContext(settings, station_factory=factory)
    for module in (health, auth, users, participants, sessions, procedures, estop, trials, design, runtime,
                   audit):
        app.include_router(module.router, prefix="/api")
    app.include_router(live.router, prefix="/api")
    # 422s list where and why, never the submitted value, and always serialise (NaN input).
    app.add_exception_handler(RequestValidationError, validation_error_handler)
    # A body larger than FESDASH_MAX_BODY_BYTES is refused with 413 while it streams in, before anything
    # parses it (Starlette's limit, inside the e-stop's path: an e-stop with any body still stops).
    app.add_middleware(RequestBodyLimitMiddleware, max_body_size=settings.max_body_bytes)
    # Added after, so outside it: POST /api/estop is answered before anything else of the app runs (only
    # the security headers, added next, wrap it: they add headers to the answer and read nothing).
    app.add_middleware(EstopFastPath)
    # Outside even that, so that every response carries them (it only adds headers to the response's
    # start message: nothing is buffered or parsed).
    app.add_middleware(SecurityHeadersMiddleware)

    @app.get("/static/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        # Served from the installed plotly package: the dashboard needs no internet (DESIGN.md section 6).
        return FileResponse(plotly_js_path(), media_type="text/javascript",
                            headers={"Cache-Control": "public, max-age=86400"})

    @app.api_route("/api/{path:path}", methods=["GET", "POST", "PUT", "PATCH", "DELETE"],
                   include_in_schema=False)
    async def unknown_api_path(path: str, request: Request) -> JSONResponse:
        # Unknown /api/... paths answer 404 in JSON, never the frontend's HTML.
        return JSONResponse({"detail": f"no such endpoint: {request.method} /api/{path}"}, status_code=404)

    frontend = Path(os.path.expanduser(str(settings.frontend_dir))) if settings.frontend_dir else \
        DEFAULT_FRONTEND_DIR
    if frontend.is_dir():
        app.mount("/", StaticFiles(directory=frontend, html=True), name="frontend")
    return app
