"""``GET /api/health``: liveness, without credentials."""

from __future__ import annotations

from fastapi import APIRouter

from fesdash import __version__

router = APIRouter(tags=["health"])


@router.get("/health")
def get_health() -> dict[str, str]:
    return {"status": "ok", "version": __version__}
