"""``/api/auth``: first-run setup, log-in, log-out, who am I, API tokens."""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, Request, Response, status

from fesdash.api.auth import tokens
from fesdash.api.auth.core import CSRF_COOKIE, SESSION_COOKIE, client_ip
from fesdash.api.auth.passwords import hash_password, needs_rehash, verify_password
from fesdash.api.deps import ContextDep, CurrentUser, PrincipalDep, SessionDep
from fesdash.api.schemas.auth import (
    LoginIn,
    LoginOut,
    SetupIn,
    SetupStatus,
    TokenCreated,
    TokenIn,
    TokenOut,
    UserOut,
)
from fesdash.api.schemas.common import PathId
from fesdash.store.models import User, utcnow
from fesdash.store.repositories import audit
from fesdash.store.repositories import users as users_repo

router = APIRouter(prefix="/auth", tags=["auth"])


def _start_session(response: Response, request: Request, ctx, db, user: User) -> LoginOut:  # noqa: ANN001
    secret, csrf = tokens.new_secret(), tokens.new_secret()
    users_repo.create_auth_session(db, tokens.digest(secret), user, csrf, client_ip(request))
    user.last_login_at = utcnow()
    max_age = int(ctx.settings.session_absolute_timeout_s)
    secure = ctx.settings.cookie_secure
    response.set_cookie(SESSION_COOKIE, secret, max_age=max_age, httponly=True, samesite="strict",
                        secure=secure, path="/")
    # The CSRF token is also readable by the page's script (not HttpOnly) so a reload keeps it.
    response.set_cookie(CSRF_COOKIE, csrf, max_age=max_age, httponly=False, samesite="strict", secure=secure,
                        path="/")
    return LoginOut(user=UserOut.model_validate(user), csrf_token=csrf)


@router.get("/setup", response_model=SetupStatus,
            summary="whether the first administrator is still to be made")
def setup_status(ctx: ContextDep, db: SessionDep) -> SetupStatus:
    return SetupStatus(needed=ctx.setup_open() and users_repo.count_users(db) == 0)


@router.post("/setup", response_model=LoginOut, status_code=201,
             responses={403: {"description": "wrong setup token"}, 409: {"description": "already set up"}})
def setup(body: SetupIn, request: Request, response: Response, ctx: ContextDep, db: SessionDep) -> LoginOut:
    """Create the first administrator with the secret of the one-time link the server printed."""
    if users_repo.count_users(db) > 0 or not ctx.setup_open():
        raise HTTPException(status.HTTP_409_CONFLICT, "setup is done: an account exists; log in instead")
    if not ctx.check_setup_token(body.token):
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            "token: not the one-time setup token the server printed at start-up")
    user = users_repo.create_user(db, body.username, hash_password(body.password), "admin")
    ctx.close_setup()
    audit.record(db, "user_created", user=user, target=f"user:{user.id}",
                 details={"username": user.username, "role": "admin", "via": "setup"}, ip=client_ip(request))
    out = _start_session(response, request, ctx, db, user)
    audit.record(db, "login", user=user, ip=client_ip(request))
    db.commit()
    return out


@router.post("/login", response_model=LoginOut,
             responses={401: {"description": "wrong user name or password"},
                        429: {"description": "too many failed log-ins"}})
def login(body: LoginIn, request: Request, response: Response, ctx: ContextDep, db: SessionDep) -> LoginOut:
    ip = client_ip(request)
    wait_s = ctx.limiter.retry_after_s(body.username, ip)
    if wait_s > 0:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                            f"too many failed log-ins for {body.username!r}; "
                            f"try again in {math.ceil(wait_s)} s",
                            headers={"Retry-After": str(math.ceil(wait_s))})
    user = users_repo.get_user_by_name(db, body.username)
    ok = verify_password(user.password_hash if user else None, body.password)
    if not ok or user is None or not user.is_active:
        ctx.limiter.failed(body.username, ip)
        audit.record(db, "login_failed", details={"username": body.username}, ip=ip)
        db.commit()
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong user name or password")
    ctx.limiter.succeeded(body.username, ip)
    if needs_rehash(user.password_hash):
        user.password_hash = hash_password(body.password)
    out = _start_session(response, request, ctx, db, user)
    audit.record(db, "login", user=user, ip=ip)
    db.commit()
    return out


@router.post("/logout", status_code=204, response_class=Response)
def logout(principal: PrincipalDep, request: Request, db: SessionDep) -> Response:
    """End this log-in session (the cookie stops working at once). A bearer token stays valid: revoke it."""
    if principal.auth_session is not None:
        users_repo.delete_auth_session(db, principal.auth_session.id)
    audit.record(db, "logout", user=principal.user, ip=client_ip(request))
    db.commit()
    response = Response(status_code=204)
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return response


@router.get("/me", response_model=UserOut)
def me(user: CurrentUser) -> User:
    return user


@router.get("/tokens", response_model=list[TokenOut], summary="your API tokens (all of them for an admin)")
def list_tokens(user: CurrentUser, db: SessionDep) -> list:
    return users_repo.list_api_tokens(db, None if user.role == "admin" else user.id)


@router.post("/tokens", response_model=TokenCreated, status_code=201)
def create_token(body: TokenIn, user: CurrentUser, request: Request, db: SessionDep) -> TokenCreated:
    """A bearer token for scripts (``Authorization: Bearer <token>``); the answer is the only time it is
    shown."""
    token, token_hash, prefix = tokens.new_api_token()
    row = users_repo.create_api_token(db, user, body.name, token_hash, prefix)
    audit.record(db, "token_created", user=user, target=f"token:{row.id}", details={"name": body.name},
                 ip=client_ip(request))
    db.commit()
    return TokenCreated(**TokenOut.model_validate(row).model_dump(), token=token)


@router.delete("/tokens/{token_id}", status_code=204, response_class=Response,
               responses={404: {"description": "no such token"}})
def revoke_token(token_id: PathId, user: CurrentUser, request: Request, db: SessionDep) -> Response:
    row = users_repo.get_api_token(db, token_id)
    if row is None or (row.user_id != user.id and user.role != "admin"):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no token {token_id}")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        audit.record(db, "token_revoked", user=user, target=f"token:{row.id}", ip=client_ip(request))
        db.commit()
    return Response(status_code=204)
