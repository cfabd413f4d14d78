"""Users, log-in sessions and API tokens.

User names are unique case-insensitively: ``Ann`` and ``ann`` are one account (the database holds a
unique index on ``lower(username)``, migration 0002), and a log-in finds the account in any case.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from fesdash.store.models import ROLES, ApiToken, AuthSession, User, utcnow


class DuplicateError(ValueError):
    """A unique name is taken; the message names the field."""


def count_users(db: Session) -> int:
    return db.scalar(select(func.count(User.id))) or 0


def create_user(db: Session, username: str, password_hash: str, role: str) -> User:
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    existing = get_user_by_name(db, username)
    if existing is not None:
        same = "is taken" if existing.username == username else f"is taken (as {existing.username!r}; " \
            "names are compared without regard to case)"
        raise DuplicateError(f"username {username!r} {same}")
    user = User(username=username, password_hash=password_hash, role=role, is_active=True)
    try:
        with db.begin_nested():  # a concurrent create of the same name fails on the index, not here
            db.add(user)
            db.flush()
    except IntegrityError:
        raise DuplicateError(f"username {username!r} is taken") from None
    return user


def get_user(db: Session, user_id: int) -> User | None:
    return db.get(User, user_id)


def get_user_by_name(db: Session, username: str) -> User | None:
    """The account named ``username`` in any case."""
    return db.scalar(select(User).where(func.lower(User.username) == username.lower()))


def list_users(db: Session) -> list[User]:
    return list(db.scalars(select(User).order_by(User.id)))


def count_active_admins(db: Session) -> int:
    return db.scalar(select(func.count(User.id)).where(User.role == "admin", User.is_active)) or 0


# -- log-in sessions ------------------------------------------------------------------------------------

def create_auth_session(db: Session, session_hash: str, user: User, csrf_token: str,
                        ip: str | None) -> AuthSession:
    now = utcnow()
    row = AuthSession(id=session_hash, user_id=user.id, csrf_token=csrf_token, created_at=now,
                      last_seen_at=now, ip=ip)
    db.add(row)
    db.flush()
    return row


def get_auth_session(db: Session, session_hash: str) -> AuthSession | None:
    return db.get(AuthSession, session_hash)


def delete_auth_session(db: Session, session_hash: str) -> None:
    db.execute(delete(AuthSession).where(AuthSession.id == session_hash))


def delete_user_sessions(db: Session, user_id: int) -> None:
    db.execute(delete(AuthSession).where(AuthSession.user_id == user_id))


def purge_auth_sessions(db: Session, idle_before: datetime, created_before: datetime) -> int:
    result = db.execute(delete(AuthSession).where(
        (AuthSession.last_seen_at < idle_before) | (AuthSession.created_at < created_before)))
    return result.rowcount or 0


# -- API tokens -----------------------------------------------------------------------------------------

def create_api_token(db: Session, user: User, name: str, token_hash: str, prefix: str) -> ApiToken:
    row = ApiToken(user_id=user.id, name=name, token_hash=token_hash, prefix=prefix)
    db.add(row)
    db.flush()
    return row


def get_api_token_by_hash(db: Session, token_hash: str) -> ApiToken | None:
    return db.scalar(select(ApiToken).where(ApiToken.token_hash == token_hash))


def get_api_token(db: Session, token_id: int) -> ApiToken | None:
    return db.get(ApiToken, token_id)


def list_api_tokens(db: Session, user_id: int | None = None) -> list[ApiToken]:
    query = select(ApiToken).order_by(ApiToken.id)
    if user_id is not None:
        query = query.where(ApiToken.user_id == user_id)
    return list(db.scalars(query))


def revoke_user_tokens(db: Session, user_id: int) -> list[int]:
    """Revoke every API token of the user that is not revoked yet; the ids of those revoked now."""
    ids = list(db.scalars(select(ApiToken.id).where(ApiToken.user_id == user_id,
                                                      ApiToken.revoked_at.is_(None))))
    if ids:
        db.execute(update(ApiToken).where(ApiToken.id.in_(ids)).values(revoked_at=utcnow()))
    return ids


def user_auth_session_ids(db: Session, user_id: int) -> list[str]:
    return list(db.scalars(select(AuthSession.id).where(AuthSession.user_id == user_id)))
