"""Trials, their events and their sample chunks."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from fesdash.store import codec
from fesdash.store.models import ClinicalSession, SampleChunk, Trial, TrialEvent, utcnow


def create_trial(db: Session, session_id: int, kind: str, parameters: dict, started_by_id: int | None,
                 model: dict | None = None) -> Trial:
    row = Trial(session_id=session_id, kind=kind, status="running", parameters=parameters, model=model,
                started_by_id=started_by_id, notes="")
    db.add(row)
    db.flush()
    return row


def get_trial(db: Session, trial_id: int) -> Trial | None:
    return db.get(Trial, trial_id)


def list_trials(db: Session, *, participant_id: int | None = None, session_id: int | None = None,
                kind: str | None = None, status: str | None = None, limit: int = 100,
                offset: int = 0) -> tuple[list[Trial], int]:
    conds = []
    if session_id is not None:
        conds.append(Trial.session_id == session_id)
    if kind is not None:
        conds.append(Trial.kind == kind)
    if status is not None:
        conds.append(Trial.status == status)
    query = select(Trial)
    count = select(func.count(Trial.id))
    if participant_id is not None:
        query = query.join(ClinicalSession, ClinicalSession.id == Trial.session_id)
        count = count.join(ClinicalSession, ClinicalSession.id == Trial.session_id)
        conds.append(ClinicalSession.participant_id == participant_id)
    if conds:
        query, count = query.where(*conds), count.where(*conds)
    rows = db.scalars(query.order_by(Trial.id.desc()).limit(limit).offset(offset))
    return list(rows), db.scalar(count) or 0


def running_trials(db: Session) -> list[Trial]:
    return list(db.scalars(select(Trial).where(Trial.status == "running")))


def finish_trial(db: Session, trial: Trial, status: str, *, reason: str | None = None,
                 metrics: dict | None = None, result: dict | None = None) -> Trial:
    trial.status = status
    trial.ended_at = utcnow()
    if reason is not None:
        trial.reason = reason
    if metrics is not None:
        trial.metrics = metrics
    if result is not None:
        trial.result = result
    trial.sample_count = count_samples(db, trial.id)
    db.flush()
    return trial


def mark_interrupted(db: Session, reason: str) -> list[int]:
    """At start-up: trials left ``running`` by a dead server become ``interrupted``, their samples kept."""
    ids = []
    for trial in running_trials(db):
        finish_trial(db, trial, "interrupted", reason=reason)
        add_event(db, trial.id, "interrupted", None, reason, {})
        ids.append(trial.id)
    return ids


def add_event(db: Session, trial_id: int, kind: str, t_s: float | None, reason: str | None,
              data: dict) -> TrialEvent:
    row = TrialEvent(trial_id=trial_id, kind=kind, t_s=t_s, reason=reason, data=data)
    db.add(row)
    if kind == "clamp":
        trial = db.get(Trial, trial_id)
        if trial is not None:
            trial.clamp_count = (trial.clamp_count or 0) + 1
    db.flush()
    return row


def list_events(db: Session, trial_id: int) -> list[TrialEvent]:
    return list(db.scalars(select(TrialEvent).where(TrialEvent.trial_id == trial_id).order_by(TrialEvent.id)))


# -- samples --------------------------------------------------------------------------------------------

def add_chunk(db: Session, trial_id: int, records: list[dict]) -> SampleChunk:
    row = SampleChunk(trial_id=trial_id, seq_first=int(records[0]["seq"]), seq_last=int(records[-1]["seq"]),
                      t_first_s=float(records[0]["t_s"]), t_last_s=float(records[-1]["t_s"]),
                      n_samples=len(records), data=codec.encode(records))
    db.add(row)
    return row


def count_samples(db: Session, trial_id: int) -> int:
    return db.scalar(select(func.coalesce(func.sum(SampleChunk.n_samples), 0))
                     .where(SampleChunk.trial_id == trial_id)) or 0


def iter_chunks(db: Session, trial_id: int) -> Iterator[dict[str, np.ndarray]]:
    rows = db.execute(select(SampleChunk.data).where(SampleChunk.trial_id == trial_id)
                      .order_by(SampleChunk.seq_first))
    for (blob,) in rows:
        yield codec.decode(blob)


def read_samples(db: Session, trial_id: int) -> dict[str, np.ndarray]:
    """All of a trial's samples as columns, in sequence order."""
    return codec.concatenate(iter_chunks(db, trial_id))
