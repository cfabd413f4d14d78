"""Shared pieces of the request and response bodies.

Numbers in request bodies are strict and finite (``FiniteFloat``, ``StrictIntField``): ``true`` is not 1,
``"5"`` is not 5, and NaN or Infinity (which Python's JSON parser accepts) are refused with a 422 naming
the field, before anything reaches the station. A JSON integer is still a number where a float is
expected. Free-form JSON (``JsonObject``: models, references, controller parameters) is bounded in size and
depth and may hold no NaN or Infinity anywhere. 422 answers list each error's place, message and type, and
never the submitted value (``validation_error_handler``).
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Generic, TypeVar, Union

from fastapi import Path, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import AfterValidator, BaseModel, ConfigDict, Discriminator, Field, Tag

T = TypeVar("T")


class Body(BaseModel):
    """Request bodies refuse unknown fields, so a misspelt key is named instead of ignored."""

    model_config = ConfigDict(extra="forbid")


class Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class Page(Out, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class TrialAccepted(Out):
    trial_id: int | None


class Message(Out):
    detail: str


Timestamp = datetime


#: Row ids are positive 64-bit integers (SQLite's INTEGER); anything else is a 422, not a database error.
MAX_ID = 2**63 - 1
PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
QueryId = Annotated[int | None, Query(ge=1, le=MAX_ID)]
Offset = Annotated[int, Query(ge=0, le=MAX_ID)]

# -- numbers in bodies -------------------------------------------------------------------------------------
#: A finite number: a JSON number (integer or not), never a bool, a string, NaN or Infinity.
FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]
#: A JSON integer, never a bool, a string or a float.
StrictIntField = Annotated[int, Field(strict=True)]
BodyId = Annotated[int, Field(strict=True, ge=1, le=MAX_ID)]

# -- free-form JSON in bodies ------------------------------------------------------------------------------
#: Bounds on free-form JSON (the body itself is also limited, FESDASH_MAX_BODY_BYTES): a CSV reference of
#: 10 minutes at 100 Hz has 120 000 numbers.
JSON_MAX_ITEMS = 200_000
JSON_MAX_DEPTH = 8
JSON_MAX_STRING = 10_000
JSON_MAX_KEY = 200


def _check_json(value: Any) -> Any:
    """Refuse NaN/Infinity anywhere, and JSON that is too deep or too large, naming where."""
    count = 0
    stack: list[tuple[Any, str, int]] = [(value, "", 0)]
    while stack:
        item, where, depth = stack.pop()
        count += 1
        if count > JSON_MAX_ITEMS:
            raise ValueError(f"has more than {JSON_MAX_ITEMS} values")
        if depth > JSON_MAX_DEPTH:
            raise ValueError(f"{where or 'the value'} is nested more than {JSON_MAX_DEPTH} levels deep")
        if isinstance(item, float) and not math.isfinite(item):
            raise ValueError(f"{where or 'the value'} must be a finite number")
        if isinstance(item, str) and len(item) > JSON_MAX_STRING:
            raise ValueError(f"{where or 'the value'} is a string longer than {JSON_MAX_STRING} characters")
        if isinstance(item, dict):
            for key, sub in item.items():
                if len(str(key)) > JSON_MAX_KEY:
                    raise ValueError(f"{where or 'the value'} has a key longer than {JSON_MAX_KEY} "
                                     "characters")
                stack.append((sub, f"{where}.{key}" if where else str(key), depth + 1))
        elif isinstance(item, list | tuple):
            for i, sub in enumerate(item):
                stack.append((sub, f"{where}[{i}]", depth + 1))
    return value


#: A free-form JSON object (validated by the code that uses it), bounded and finite.
JsonObject = Annotated[dict[str, Any], AfterValidator(_check_json)]
#: A short name (presets, controllers).
Name = Annotated[str, Field(min_length=1, max_length=64)]


def check_json_object(value: Any) -> Any:
    """For a field that takes a name or a JSON object: the object's bounds (``JsonObject``)."""
    return _check_json(value) if isinstance(value, dict) else value


def _name_or_object(value: Any) -> str:
    return "name" if isinstance(value, str) else "object"


def name_or(model: Any) -> Any:
    """``Name | model``, chosen by the JSON type, so that an error comes from the branch that was meant (a
    plain union reports every branch's refusal)."""
    return Annotated[Union[Annotated[Name, Tag("name")], Annotated[model, Tag("object")]],  # noqa: UP007
                     Discriminator(_name_or_object)]


# -- 422 answers -------------------------------------------------------------------------------------------
#: Longest piece of a location echoed back: a key is the client's own text (field names are at most 64).
MAX_LOC_PART = 64


def _loc_part(part: Any) -> str | int:
    if isinstance(part, int) and not isinstance(part, bool):
        return part
    text = str(part)
    return text if len(text) <= MAX_LOC_PART else text[:MAX_LOC_PART] + "..."


def validation_errors(errors: Any) -> list[dict[str, Any]]:
    """FastAPI's ``detail`` list (``loc``, ``msg``, ``type``) without ``input`` or ``ctx``: the answer
    never repeats what was sent (it may be a password or a participant's data) and always serialises (the
    input may be NaN, which JSON cannot carry)."""
    out = []
    for error in errors:
        msg = str(error.get("msg", "invalid value")).removeprefix("Value error, ")
        out.append({"loc": [_loc_part(p) for p in error.get("loc", ())], "msg": msg,
                    "type": str(error.get("type", "value_error"))})
    return out


async def validation_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """The app's handler of ``RequestValidationError`` (422)."""
    errors = exc.errors() if isinstance(exc, RequestValidationError) else []
    return JSONResponse({"detail": validation_errors(errors)}, status_code=422)
