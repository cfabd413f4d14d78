"""Who is asking: a server-side log-in session (cookie + CSRF header) or a bearer token.

Cookie sessions end after ``session_idle_timeout_s`` without a request and ``session_absolute_timeout_s``
after log-in, whichever comes first; log-out deletes the row. A state-changing request authenticated by the
cookie must carry the session's CSRF token in ``X-CSRF-Token`` (SameSite=Strict already stops most
cross-site requests; the header closes the rest). Bearer tokens are for scripts and need no CSRF token.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from fastapi import HTTPException, Request, status
from sqlalchemy.orm import Session

from fesdash.config import Settings
from fesdash.store.models import AuthSession, User, utcnow
from fesdash.store.repositories import users as users_repo

from . import tokens

SESSION_COOKIE = "fesdash_session"
CSRF_COOKIE = "fesdash_csrf"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: last_seen_at is written at most this often (every request would make every GET a write).
TOUCH_INTERVAL = timedelta(seconds=15)


@dataclass
class Principal:
    user: User
    via: str  # "cookie" or "token"
    auth_session: AuthSession | None = None


LOG_IN_FIRST = "log in first (session cookie or Authorization: Bearer token)"


def unauthorized(detail: str = LOG_IN_FIRST) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, detail, headers={"WWW-Authenticate": "Bearer"})


def _bearer(request_headers) -> str | None:  # noqa: ANN001
    value = request_headers.get("authorization")
    if not value:
        return None
    scheme, _, credentials = value.partition(" ")
    if scheme.lower() != "bearer" or not credentials.strip():
        raise unauthorized("Authorization header must be 'Bearer <token>'")
    return credentials.strip()


def session_expired(row: AuthSession, settings: Settings, now: datetime) -> bool:
    return (now - row.last_seen_at > timedelta(seconds=settings.session_idle_timeout_s)
            or now - row.created_at > timedelta(seconds=settings.session_absolute_timeout_s))


def authenticate(db: Session, settings: Settings, headers, cookies,
                 method: str | None) -> Principal:  # noqa: ANN001
    """Resolve the caller or raise 401 (and 403 for a cookie request without its CSRF token)."""
    now = utcnow()
    bearer = _bearer(headers)
    if bearer is not None:
        row = users_repo.get_api_token_by_hash(db, tokens.digest(bearer))
        if row is None or row.revoked_at is not None or not row.user.is_active:
            raise unauthorized("the token is unknown or revoked")
        if row.last_used_at is None or now - row.last_used_at > TOUCH_INTERVAL:
            row.last_used_at = now
            db.commit()
        return Principal(row.user, "token")
    secret = cookies.get(SESSION_COOKIE)
    if not secret:
        raise unauthorized()
    row = users_repo.get_auth_session(db, tokens.digest(secret))
    if row is None:
        raise unauthorized("the log-in session has ended; log in again")
    if session_expired(row, settings, now) or not row.user.is_active:
        users_repo.delete_auth_session(db, row.id)
        db.commit()
        raise unauthorized("the log-in session has timed out; log in again")
    if method is not None and method not in SAFE_METHODS and not tokens.same(headers.get(CSRF_HEADER),
                                                                               row.csrf_token):
        raise HTTPException(status.HTTP_403_FORBIDDEN, f"missing or wrong {CSRF_HEADER} header")
    if now - row.last_seen_at > TOUCH_INTERVAL:
        row.last_seen_at = now
        db.commit()
    return Principal(row.user, "cookie", row)


def client_ip(request: Request) -> str:
    return request.client.host if request.client else "unknown"
