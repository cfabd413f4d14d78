"""``/api/auth``: first-run setup, log-in, log-out, who am I, API tokens.

The log-in is ``async`` on purpose: its attempt is counted (``LoginRateLimiter.begin``) and it waits for
a password-hashing slot on the event loop, so a flood of log-ins holds no worker thread while it waits
(``passwords.HASH_SLOTS``); only the database work and the Argon2 check run on a thread.
"""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, Request, Response, status
from starlette.concurrency import run_in_threadpool

from fesdash.api.auth import tokens
from fesdash.api.auth.core import CSRF_COOKIE, SESSION_COOKIE, client_ip
from fesdash.api.auth.passwords import (
    HashingBusy,
    hash_password,
    hashing_slot,
    hashing_slot_blocking,
    needs_rehash,
    verify_password,
)
from fesdash.api.auth.ratelimit import LoginRefused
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
    try:
        with hashing_slot_blocking():
            password_hash = hash_password(body.password)
    except HashingBusy as exc:
        raise busy(exc) from None
    try:
        user = users_repo.create_user(db, body.username, password_hash, "admin")
    except users_repo.DuplicateError as exc:  # a concurrent setup took the name
        raise HTTPException(status.HTTP_409_CONFLICT, f"username: {exc}") from None
    ctx.close_setup()
    audit.record(db, "user_created", user=user, target=f"user:{user.id}",
                 details={"username": user.username, "role": "admin", "via": "setup"}, ip=client_ip(request))
    out = _start_session(response, request, ctx, db, user)
    audit.record(db, "login", user=user, ip=client_ip(request))
    db.commit()
    return out


def busy(exc: HashingBusy) -> HTTPException:
    return HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(exc), headers={"Retry-After": "2"})


def _refused(username: str, exc: LoginRefused) -> HTTPException:
    wait = math.ceil(exc.retry_after_s)
    if exc.scope == "account":
        detail = (f"too many failed log-ins for {username!r}: the account is locked for {wait} s "
                  "(an administrator can unlock it under Users)")
    else:
        detail = f"too many failed log-ins for {username!r} from this address; try again in {wait} s"
    return HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail, headers={"Retry-After": str(wait)})


@router.post("/login", response_model=LoginOut,
             responses={401: {"description": "wrong user name or password"},
                        429: {"description": "too many failed log-ins (address or account)"},
                        503: {"description": "too many log-ins at once; try again"}})
async def login(body: LoginIn, request: Request, response: Response) -> LoginOut:
    ctx = request.app.state.context  # no dependencies: each would take a worker thread
    ip = client_ip(request)
    try:
        attempt = ctx.limiter.begin(body.username, ip)  # counted as a failure until it succeeds
    except LoginRefused as exc:
        raise _refused(body.username, exc) from None
    try:
        async with hashing_slot():
            return await run_in_threadpool(_check_login, ctx, body, request, response, ip, attempt)
    except HashingBusy as exc:
        ctx.limiter.cancel(attempt)  # no password was checked: not a guess
        raise busy(exc) from None


def _check_login(ctx, body: LoginIn, request: Request, response: Response, ip: str,  # noqa: ANN001
                 attempt) -> LoginOut:  # noqa: ANN001
    with ctx.session_factory() as db:
        user = users_repo.get_user_by_name(db, body.username)
        ok = verify_password(user.password_hash if user else None, body.password)
        if not ok or user is None or not user.is_active:
            audit.record(db, "login_failed", details={"username": body.username}, ip=ip)
            db.commit()
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong user name or password")
        ctx.limiter.succeeded(attempt)
        if needs_rehash(user.password_hash):
            user.password_hash = hash_password(body.password)
        out = _start_session(response, request, ctx, db, user)
        audit.record(db, "login", user=user, ip=ip)
        db.commit()
        return out


@router.post("/logout", status_code=204, response_class=Response)
def logout(principal: PrincipalDep, request: Request, ctx: ContextDep, db: SessionDep) -> Response:
    """End this log-in session (the cookie stops working at once). A bearer token stays valid: revoke it."""
    if principal.auth_session is not None:
        users_repo.delete_auth_session(db, principal.auth_session.id)
    audit.record(db, "logout", user=principal.user, ip=client_ip(request))
    db.commit()
    if principal.auth_session is not None:  # its live streams end with it
        ctx.hub.revoke("logged out", auth_session_id=principal.auth_session.id)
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
def revoke_token(token_id: PathId, user: CurrentUser, request: Request, ctx: ContextDep,
                 db: SessionDep) -> Response:
    row = users_repo.get_api_token(db, token_id)
    if row is None or (row.user_id != user.id and user.role != "admin"):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no token {token_id}")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        audit.record(db, "token_revoked", user=user, target=f"token:{row.id}", ip=client_ip(request))
        db.commit()
    ctx.hub.revoke("the API token was revoked", api_token_id=row.id)
    return Response(status_code=204)
