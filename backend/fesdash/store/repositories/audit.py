"""The audit log (DESIGN.md section 4, issue 6): append-only."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from fesdash.store.models import AuditEvent, User


def record(db: Session, action: str, *, user: User | None = None, target: str | None = None,
           details: dict | None = None, ip: str | None = None) -> AuditEvent:
    row = AuditEvent(action=action, user_id=user.id if user else None,
                     username=user.username if user else None, target=target, details=details or {}, ip=ip)
    db.add(row)
    db.flush()
    return row


def list_events(db: Session, *, action: str | None = None, limit: int = 100,
                offset: int = 0) -> tuple[list[AuditEvent], int]:
    query = select(AuditEvent)
    count = select(func.count(AuditEvent.id))
    if action:
        query = query.where(AuditEvent.action == action)
        count = count.where(AuditEvent.action == action)
    rows = db.scalars(query.order_by(AuditEvent.id.desc()).limit(limit).offset(offset))
    return list(rows), db.scalar(count) or 0
