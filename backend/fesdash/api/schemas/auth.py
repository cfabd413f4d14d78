from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import Field, StrictBool, ValidationInfo, field_validator

from fesdash.api.auth.passwords import MAX_PASSWORD_LENGTH, MIN_PASSWORD_LENGTH, password_problem

from .common import Body, Out

Role = Literal["admin", "clinician"]
#: ASCII only: names are unique case-insensitively (``lower(username)`` in the store), and SQLite's lower()
#: folds ASCII letters only, so Python and both databases agree on what "the same name" is.
USERNAME_PATTERN = r"^[A-Za-z0-9_.@-]+$"
Username = Field(min_length=1, max_length=64, pattern=USERNAME_PATTERN)
Password = Field(min_length=MIN_PASSWORD_LENGTH, max_length=MAX_PASSWORD_LENGTH,
                 description=f"at least {MIN_PASSWORD_LENGTH} characters, not a common password and not "
                             "built on the user name")


def check_new_password(value: str | None, info: ValidationInfo) -> str | None:
    """A new password obeys the rules of ``passwords.password_problem`` (the 422 names the field)."""
    if value is None:
        return None
    username = info.data.get("username") if info.data else None
    problem = password_problem(value, username if isinstance(username, str) else None)
    if problem is not None:
        raise ValueError(problem)
    return value


class UserOut(Out):
    id: int
    username: str
    role: Role
    is_active: bool
    created_at: datetime
    last_login_at: datetime | None


class LoginIn(Body):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1024)


class LoginOut(Out):
    user: UserOut
    csrf_token: str


class SetupStatus(Out):
    needed: bool


class SetupIn(Body):
    token: str = Field(min_length=1, max_length=200, description="the secret of the one-time setup link")
    username: str = Username
    password: str = Password

    _password_rules = field_validator("password")(check_new_password)


class TokenIn(Body):
    name: str = Field(min_length=1, max_length=100)


class TokenOut(Out):
    id: int
    name: str
    prefix: str
    user_id: int
    created_at: datetime
    last_used_at: datetime | None
    revoked_at: datetime | None


class TokenCreated(TokenOut):
    token: str = Field(description="shown once; only its hash is kept")


class UserIn(Body):
    username: str = Username
    password: str = Password
    role: Role

    _password_rules = field_validator("password")(check_new_password)


class UserPatch(Body):
    """A field left out is unchanged. A new password also ends the user's log-in sessions and revokes
    their API tokens."""

    role: Role | None = None
    is_active: StrictBool | None = None
    password: str | None = Field(default=None, min_length=MIN_PASSWORD_LENGTH, max_length=MAX_PASSWORD_LENGTH)

    _password_rules = field_validator("password")(check_new_password)


class UnlockOut(Out):
    detail: str
    was_locked: bool
