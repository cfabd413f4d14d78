from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import Field

from .common import Body, Out

Role = Literal["admin", "clinician"]
Username = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
Password = Field(min_length=8, max_length=1024)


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


class UserPatch(Body):
    role: Role | None = None
    is_active: bool | None = None
    password: str | None = Field(default=None, min_length=8, max_length=1024)
