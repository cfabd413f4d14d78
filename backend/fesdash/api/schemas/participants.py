from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import Field

from .common import Body, Out, StrictIntField

Code = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$",
             description="pseudonymous code (letters, digits, _ . -)")


class IdentityIn(Body):
    """Identity data, kept apart from the pseudonymous record; only the export shows it."""

    full_name: str | None = Field(default=None, max_length=200)
    contact: str | None = Field(default=None, max_length=2000)


class ParticipantIn(Body):
    code: str = Code
    side: Literal["left", "right"] | None = None
    birth_year: StrictIntField | None = Field(default=None, ge=1900, le=2100)
    condition: str | None = Field(default=None, max_length=2000)
    notes: str = Field(default="", max_length=20000)
    identity: IdentityIn | None = None


class ParticipantPatch(Body):
    code: str | None = Field(default=None, min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    side: Literal["left", "right"] | None = None
    birth_year: StrictIntField | None = Field(default=None, ge=1900, le=2100)
    condition: str | None = Field(default=None, max_length=2000)
    notes: str | None = Field(default=None, max_length=20000)
    identity: IdentityIn | None = None


class ParticipantOut(Out):
    id: int
    code: str
    side: str | None
    birth_year: int | None
    condition: str | None
    notes: str
    created_at: datetime
    updated_at: datetime
    has_identity: bool = False


class ModelOut(Out):
    id: int
    participant_id: int
    session_id: int | None
    trial_id: int | None
    version: int
    mode: str
    model: dict[str, Any]
    identification: dict[str, Any]
    created_at: datetime
