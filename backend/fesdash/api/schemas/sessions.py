from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import Field

from .common import Body, BodyId, Out


class SessionIn(Body):
    participant_id: BodyId
    device: Literal["virtual", "serial"] = "virtual"
    virtual_participant: str | dict[str, Any] | None = Field(
        default=None, description="preset name or the virtual-participant JSON of DESIGN.md section 5; "
                                  "default: the station's FESDASH_VIRTUAL_PARTICIPANT")
    notes: str = Field(default="", max_length=20000)


class ChecklistIn(Body):
    confirmed: bool
    items: dict[str, bool] = Field(default_factory=dict)


class LimitsIn(Body):
    clinician_cap: float | None = Field(default=None, ge=0, description="stimulation cap, device units")
    force_cap_n: float | None = Field(default=None, gt=0, description="measured force above it stops")
    max_stimulation_s: float | None = Field(default=None, gt=0, description="stimulation time per session")


class MaxVoltageTestIn(Body):
    start: float | None = Field(default=None, ge=0)
    step: float | None = Field(default=None, gt=0)
    step_duration_s: float | None = Field(default=None, gt=0)
    ceiling: float | None = Field(default=None, gt=0)


class IdentificationIn(Body):
    mode: Literal["full", "irc"] = "full"


class ControllerIn(Body):
    name: str = Field(min_length=1, max_length=64)
    parameters: dict[str, Any] = Field(default_factory=dict)


class TrackingIn(Body):
    controller: str | ControllerIn = "hybrid-adrc"
    reference: dict[str, Any]
    duration_s: float = Field(gt=0, le=600)


class SessionOut(Out):
    id: int
    participant_id: int
    participant_code: str | None = None
    device: str
    virtual_participant: dict[str, Any] | None
    status: str
    checklist: dict[str, Any] | None
    checklist_confirmed_at: datetime | None
    limits: dict[str, Any]
    tolerated_max: float | None
    notes: str
    opened_by_id: int | None
    created_at: datetime
    closed_at: datetime | None
    model: dict[str, Any] | None = None
    model_id: int | None = None
    active: bool = False
