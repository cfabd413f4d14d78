"""Dependencies of the routers, as ``Annotated`` aliases (full-stack-fastapi-template style)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from sqlalchemy.orm import Session

from fesdash.api.auth.core import Principal, authenticate
from fesdash.api.context import AppContext
from fesdash.config import Settings
from fesdash.store.models import User


def get_context(request: Request) -> AppContext:
    return request.app.state.context


ContextDep = Annotated[AppContext, Depends(get_context)]


def get_settings(ctx: ContextDep) -> Settings:
    return ctx.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_db(ctx: ContextDep) -> Iterator[Session]:
    with ctx.session_factory() as db:
        yield db


SessionDep = Annotated[Session, Depends(get_db)]


def get_principal(request: Request, db: SessionDep, ctx: ContextDep) -> Principal:
    return authenticate(db, ctx.settings, request.headers, request.cookies, request.method)


PrincipalDep = Annotated[Principal, Depends(get_principal)]


def get_current_user(principal: PrincipalDep) -> User:
    return principal.user


#: Any logged-in user. Clinicians and admins may both run sessions (an admin is also a clinician).
CurrentUser = Annotated[User, Depends(get_current_user)]


def get_admin(user: CurrentUser) -> User:
    if user.role != "admin":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "this needs an administrator")
    return user


AdminUser = Annotated[User, Depends(get_admin)]
