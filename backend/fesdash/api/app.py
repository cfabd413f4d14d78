"""The FastAPI application factory: the composition root (DESIGN.md section 1)."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from fesdash import __version__
from fesdash.api.routes import health
from fesdash.config import Settings, load_settings


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or load_settings()
    app = FastAPI(title="fesdash", version=__version__, docs_url="/docs", openapi_url="/api/openapi.json")
    app.state.settings = settings
    app.include_router(health.router, prefix="/api")

    @app.api_route("/api/{path:path}", methods=["GET", "POST", "PUT", "PATCH", "DELETE"],
                   include_in_schema=False)
    async def unknown_api_path(path: str, request: Request) -> JSONResponse:
        # Unknown /api/... paths answer 404 in JSON, never the frontend's HTML.
        return JSONResponse({"detail": f"no such endpoint: {request.method} /api/{path}"}, status_code=404)

    return app
