from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Field, StrictBool, field_validator

from .common import Body, BodyId, FiniteFloat, JsonObject, Name, Out, check_json_object, name_or

#: Checklist items: the three required ones and a few of the clinic's own.
MAX_CHECKLIST_ITEMS = 32
#: Controller parameters: the presets have about a dozen.
MAX_CONTROLLER_PARAMETERS = 64
ChecklistKey = Annotated[str, Field(min_length=1, max_length=64)]


class SessionIn(Body):
    participant_id: BodyId
    device: Literal["virtual", "serial"] = "virtual"
    virtual_participant: name_or(dict[str, Any]) | None = Field(
        default=None, description="preset name or the virtual-participant JSON of DESIGN.md section 5; "
                                  "default: the station's FESDASH_VIRTUAL_PARTICIPANT")
    notes: str = Field(default="", max_length=20000)

    _bounded = field_validator("virtual_participant")(check_json_object)


class ChecklistIn(Body):
    # Strict booleans: a safety confirmation is true, not 1 or "yes".
    confirmed: StrictBool
    items: dict[ChecklistKey, StrictBool] = Field(default_factory=dict, max_length=MAX_CHECKLIST_ITEMS)


class LimitsIn(Body):
    clinician_cap: FiniteFloat | None = Field(default=None, ge=0, description="stimulation cap, device units")
    force_cap_n: FiniteFloat | None = Field(default=None, gt=0, description="measured force above it stops")
    max_stimulation_s: FiniteFloat | None = Field(default=None, gt=0,
                                                  description="stimulation time per session")


class MaxVoltageTestIn(Body):
    start: FiniteFloat | None = Field(default=None, ge=0)
    step: FiniteFloat | None = Field(default=None, gt=0)
    step_duration_s: FiniteFloat | None = Field(default=None, gt=0)
    ceiling: FiniteFloat | None = Field(default=None, gt=0)


class IdentificationIn(Body):
    mode: Literal["full", "irc"] = "full"


class ControllerIn(Body):
    name: Name
    parameters: JsonObject = Field(default_factory=dict, max_length=MAX_CONTROLLER_PARAMETERS)


class TrackingIn(Body):
    controller: name_or(ControllerIn) = "hybrid-adrc"
    reference: JsonObject
    duration_s: FiniteFloat = Field(gt=0, le=600)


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
