"""Who is asking: a server-side log-in session (cookie + CSRF header) or a bearer token.

Cookie sessions end after ``session_idle_timeout_s`` without a request and ``session_absolute_timeout_s``
after log-in, whichever comes first; log-out deletes the row. A state-changing request authenticated by the
cookie must carry the session's CSRF token in ``X-CSRF-Token`` (SameSite=Strict already stops most
cross-site requests; the header closes the rest). Bearer tokens are for scripts and need no CSRF token.

``client_ip`` is the address a request came from: the TCP peer, or, only when the peer is one of
``FESDASH_TRUSTED_PROXIES``, the address that proxy saw (``X-Forwarded-For``, read from the right). Anyone
can send that header; believing it from any peer would let a client choose its address, and so escape the
log-in limits and write what it likes into the audit log.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from datetime import datetime, timedelta
from functools import lru_cache

from fastapi import HTTPException, status
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from fesdash.config import IPNetwork, Settings, parse_networks
from fesdash.store.models import ApiToken, AuthSession, User, utcnow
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
    api_token: ApiToken | None = None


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


def authenticate(db: Session, settings: Settings, headers, cookies,  # noqa: ANN001
                 method: str | None, *, touch: bool = True) -> Principal:
    """Resolve the caller or raise 401 (and 403 for a cookie request without its CSRF token).

    ``touch=False`` checks without counting as activity (the WebSocket's periodic re-check: an open live
    view must not keep an idle log-in alive by itself)."""
    now = utcnow()
    bearer = _bearer(headers)
    if bearer is not None:
        row = users_repo.get_api_token_by_hash(db, tokens.digest(bearer))
        if row is None or row.revoked_at is not None or not row.user.is_active:
            raise unauthorized("the token is unknown or revoked")
        if touch and (row.last_used_at is None or now - row.last_used_at > TOUCH_INTERVAL):
            row.last_used_at = now
            db.commit()
        return Principal(row.user, "token", api_token=row)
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
    if touch and now - row.last_seen_at > TOUCH_INTERVAL:
        row.last_seen_at = now
        db.commit()
    return Principal(row.user, "cookie", row)


@lru_cache(maxsize=8)
def _networks(trusted: str) -> tuple[IPNetwork, ...]:
    return parse_networks(trusted)


def _trusted(address: str, networks: tuple[IPNetwork, ...]) -> bool:
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        return False
    return any(ip in net for net in networks if net.version == ip.version)


def forwarded_client(peer: str, forwarded_for: list[str], networks: tuple[IPNetwork, ...]) -> str:
    """The client's address behind trusted proxies: walk ``X-Forwarded-For`` from the right (each proxy
    appends the address it saw) while the hop we are at is a trusted proxy; the first untrusted address is
    the client. An entry that is not an IP address ends the walk at the last proxy."""
    address = peer
    hops = [hop.strip() for value in forwarded_for for hop in value.split(",") if hop.strip()]
    while hops and _trusted(address, networks):
        hop = hops.pop()
        try:
            address = str(ipaddress.ip_address(hop))
        except ValueError:
            break
    return address


def client_ip(request: HTTPConnection) -> str:
    """The address the request came from (see the module's docstring); ``unknown`` without a peer."""
    peer = request.client.host if request.client else None
    if peer is None:
        return "unknown"
    settings = getattr(request.app.state, "settings", None)
    networks = _networks(settings.trusted_proxies) if settings is not None else ()
    if not networks or not _trusted(peer, networks):
        return peer
    return forwarded_client(peer, request.headers.getlist("x-forwarded-for"), networks)
