"""Users, log-in sessions and API tokens."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from fesdash.store.models import ROLES, ApiToken, AuthSession, User, utcnow


class DuplicateError(ValueError):
    """A unique name is taken; the message names the field."""


def count_users(db: Session) -> int:
    return db.scalar(select(func.count(User.id))) or 0


def create_user(db: Session, username: str, password_hash: str, role: str) -> User:
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, not {role!r}")
    if get_user_by_name(db, username) is not None:
        raise DuplicateError(f"username {username!r} is taken")
    user = User(username=username, password_hash=password_hash, role=role, is_active=True)
    db.add(user)
    db.flush()
    return user


def get_user(db: Session, user_id: int) -> User | None:
    return db.get(User, user_id)


def get_user_by_name(db: Session, username: str) -> User | None:
    return db.scalar(select(User).where(User.username == username))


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
