from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from .common import Body, Out, StrictIntField


class TrialEventOut(Out):
    id: int
    kind: str
    t_s: float | None
    reason: str | None
    data: dict[str, Any]
    created_at: datetime


class TrialSummary(Out):
    id: int
    session_id: int
    kind: str
    status: str
    parameters: dict[str, Any]
    metrics: dict[str, Any] | None
    reason: str | None
    notes: str
    pain_rating: int | None
    sample_count: int
    clamp_count: int
    started_by_id: int | None
    started_at: datetime
    ended_at: datetime | None


class TrialOut(TrialSummary):
    participant_id: int
    participant_code: str
    model: dict[str, Any] | None
    result: dict[str, Any] | None
    events: list[TrialEventOut]


class TrialPatch(Body):
    notes: str | None = Field(default=None, max_length=20000)
    pain_rating: StrictIntField | None = Field(default=None, ge=0, le=10)
