"""Clinical sessions."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from fesdash.store.models import ClinicalSession, utcnow


def create_session(db: Session, participant_id: int, device: str, virtual_participant: dict | None,
                   opened_by_id: int | None, notes: str = "") -> ClinicalSession:
    row = ClinicalSession(participant_id=participant_id, device=device,
                          virtual_participant=virtual_participant, status="open", limits={}, notes=notes,
                          opened_by_id=opened_by_id)
    db.add(row)
    db.flush()
    return row


def get_session(db: Session, session_id: int) -> ClinicalSession | None:
    return db.get(ClinicalSession, session_id)


def list_sessions(db: Session, *, participant_id: int | None = None, status: str | None = None,
                  limit: int = 100, offset: int = 0) -> tuple[list[ClinicalSession], int]:
    query = select(ClinicalSession)
    count = select(func.count(ClinicalSession.id))
    if participant_id is not None:
        query = query.where(ClinicalSession.participant_id == participant_id)
        count = count.where(ClinicalSession.participant_id == participant_id)
    if status is not None:
        query = query.where(ClinicalSession.status == status)
        count = count.where(ClinicalSession.status == status)
    rows = db.scalars(query.order_by(ClinicalSession.id.desc()).limit(limit).offset(offset))
    return list(rows), db.scalar(count) or 0


def close_open_sessions(db: Session) -> int:
    """At start-up: sessions left open by a dead server are closed (the station forgot them)."""
    rows = list(db.scalars(select(ClinicalSession).where(ClinicalSession.status == "open")))
    for row in rows:
        row.status = "closed"
        row.closed_at = utcnow()
    db.flush()
    return len(rows)
