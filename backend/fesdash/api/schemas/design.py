from __future__ import annotations

from typing import Any

from pydantic import Field, model_validator

from .common import Body, BodyId, FiniteFloat, JsonObject, Name, Out, StrictIntField, name_or
from .sessions import ControllerIn


class _ModelSource(Body):
    session_id: BodyId | None = Field(default=None, description="use this session's identified model")
    model: JsonObject | None = Field(default=None, description="or a model JSON")

    @model_validator(mode="after")
    def _one_source(self) -> _ModelSource:
        if (self.session_id is None) == (self.model is None):
            raise ValueError("give exactly one of session_id or model")
        return self


class SimulateIn(_ModelSource):
    controller: name_or(ControllerIn) = "hybrid-adrc"
    reference: JsonObject
    duration_s: FiniteFloat = Field(default=16.0, gt=0, le=120)
    seed: StrictIntField = Field(default=0, ge=0, le=2**31 - 1)


class TuneIn(_ModelSource):
    controller: Name = "hybrid-adrc"


class SimulateOut(Out):
    controller: dict[str, Any]
    reference: dict[str, Any]
    duration_s: float
    period_s: float
    metrics: dict[str, Any]
    t_s: list[float]
    reference_n: list[float]
    force_n: list[float]
    command: list[float]
    stimulation: list[float]
    z1: list[float]


class TuneOut(Out):
    controller: str
    parameters: dict[str, Any]
