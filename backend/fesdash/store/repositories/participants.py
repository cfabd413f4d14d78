"""Participants, their identity data (kept apart) and their identified models."""

from __future__ import annotations

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from fesdash.store.models import IdentifiedModel, Participant, ParticipantIdentity
from fesdash.store.repositories.users import DuplicateError

EDITABLE_FIELDS = ("code", "side", "birth_year", "condition", "notes")


def create_participant(db: Session, code: str, identity: dict | None = None, **fields: object) -> Participant:
    if get_by_code(db, code) is not None:
        raise DuplicateError(f"code {code!r} is taken")
    values = {"notes": "", **{k: v for k, v in fields.items() if k in EDITABLE_FIELDS and k != "code"}}
    row = Participant(code=code, **values)
    if identity:
        row.identity = ParticipantIdentity(**identity)
    db.add(row)
    db.flush()
    return row


def get_participant(db: Session, participant_id: int) -> Participant | None:
    return db.get(Participant, participant_id)


def get_by_code(db: Session, code: str) -> Participant | None:
    return db.scalar(select(Participant).where(Participant.code == code))


def list_participants(db: Session, *, search: str | None = None, limit: int = 100,
                      offset: int = 0) -> tuple[list[Participant], int]:
    query = select(Participant)
    count = select(func.count(Participant.id))
    if search:
        pattern = f"%{search}%"
        cond = or_(Participant.code.ilike(pattern), Participant.notes.ilike(pattern),
                   Participant.condition.ilike(pattern))
        query, count = query.where(cond), count.where(cond)
    rows = db.scalars(query.order_by(Participant.code).limit(limit).offset(offset))
    return list(rows), db.scalar(count) or 0


def update_participant(db: Session, row: Participant, changes: dict, identity: dict | None = None) -> dict:
    """Apply ``changes``; returns ``{field: [old, new]}`` of what actually changed (for the audit log)."""
    if "code" in changes and changes["code"] != row.code:
        other = get_by_code(db, str(changes["code"]))
        if other is not None:
            raise DuplicateError(f"code {changes['code']!r} is taken")
    diff = {}
    for key, value in changes.items():
        if key in EDITABLE_FIELDS and getattr(row, key) != value:
            diff[key] = [getattr(row, key), value]
            setattr(row, key, value)
    if identity is not None:
        if row.identity is None:
            row.identity = ParticipantIdentity()
        for key, value in identity.items():
            setattr(row.identity, key, value)
        diff["identity"] = ["(kept apart)", "(changed)"]
    db.flush()
    return diff


def delete_participant(db: Session, row: Participant) -> None:
    """Delete the participant and everything of theirs (sessions, trials, samples, models) by cascade."""
    db.delete(row)
    db.flush()


# -- identified models ----------------------------------------------------------------------------------

def add_model(db: Session, participant_id: int, session_id: int | None, trial_id: int | None, mode: str,
              model: dict, identification: dict) -> IdentifiedModel:
    last = db.scalar(select(func.max(IdentifiedModel.version))
                     .where(IdentifiedModel.participant_id == participant_id)) or 0
    row = IdentifiedModel(participant_id=participant_id, session_id=session_id, trial_id=trial_id,
                          version=last + 1, mode=mode, model=model, identification=identification)
    db.add(row)
    db.flush()
    return row


def list_models(db: Session, participant_id: int) -> list[IdentifiedModel]:
    return list(db.scalars(select(IdentifiedModel).where(IdentifiedModel.participant_id == participant_id)
                           .order_by(IdentifiedModel.version)))


def latest_session_model(db: Session, session_id: int) -> IdentifiedModel | None:
    return db.scalar(select(IdentifiedModel).where(IdentifiedModel.session_id == session_id)
                     .order_by(IdentifiedModel.version.desc()).limit(1))
