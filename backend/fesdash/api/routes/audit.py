"""``GET /api/audit``: the audit log, newest first (administrators only)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from fesdash.api.deps import AdminUser, SessionDep
from fesdash.api.schemas.audit import AuditOut
from fesdash.api.schemas.common import Offset, Page
from fesdash.store.repositories import audit

router = APIRouter(prefix="/audit", tags=["audit"])


@router.get("", response_model=Page[AuditOut])
def list_audit(admin: AdminUser, db: SessionDep, action: Annotated[str | None, Query(max_length=64)] = None,
               limit: Annotated[int, Query(ge=1, le=1000)] = 100,
               offset: Offset = 0) -> dict:
    rows, total = audit.list_events(db, action=action, limit=limit, offset=offset)
    return {"items": rows, "total": total, "limit": limit, "offset": offset}
