"""``/api/users``: accounts and roles (administrators only)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, status

from fesdash.api.auth.core import client_ip
from fesdash.api.auth.passwords import HashingBusy, hash_password, hashing_slot_blocking, password_problem
from fesdash.api.deps import AdminUser, ContextDep, SessionDep
from fesdash.api.schemas.auth import UnlockOut, UserIn, UserOut, UserPatch
from fesdash.api.schemas.common import PathId
from fesdash.store.models import User
from fesdash.store.repositories import audit
from fesdash.store.repositories import users as users_repo

router = APIRouter(prefix="/users", tags=["users"])
NOT_FOUND = {404: {"description": "no such user"}}


def _hash(password: str) -> str:
    try:
        with hashing_slot_blocking():
            return hash_password(password)
    except HashingBusy as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(exc), headers={"Retry-After": "2"}) \
            from None


@router.get("", response_model=list[UserOut])
def list_users(admin: AdminUser, db: SessionDep) -> list[User]:
    return users_repo.list_users(db)


@router.post("", response_model=UserOut, status_code=201, responses={409: {"description": "name taken"}})
def create_user(body: UserIn, admin: AdminUser, request: Request, db: SessionDep) -> User:
    """A new account. User names are unique without regard to case (``Ann`` is ``ann``)."""
    try:
        user = users_repo.create_user(db, body.username, _hash(body.password), body.role)
    except users_repo.DuplicateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, f"username: {exc}") from None
    audit.record(db, "user_created", user=admin, target=f"user:{user.id}",
                 details={"username": user.username, "role": user.role}, ip=client_ip(request))
    db.commit()
    return user


@router.get("/{user_id}", response_model=UserOut, responses=NOT_FOUND)
def get_user(user_id: PathId, admin: AdminUser, db: SessionDep) -> User:
    user = users_repo.get_user(db, user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {user_id}")
    return user


@router.patch("/{user_id}", response_model=UserOut,
              responses={**NOT_FOUND, 409: {"description": "last administrator"}})
def update_user(user_id: PathId, body: UserPatch, admin: AdminUser, request: Request, ctx: ContextDep,
                db: SessionDep) -> User:
    """Change a role, (de)activate an account or set a new password; ending the last active administrator
    is refused. Deactivating or a new password ends the user's log-in sessions and live streams; a new
    password also revokes the user's API tokens (whoever knew the old password may have made them)."""
    user = get_user(user_id, admin, db)
    demoted = (body.role is not None and body.role != "admin") or body.is_active is False
    if user.role == "admin" and user.is_active and demoted and users_repo.count_active_admins(db) <= 1:
        raise HTTPException(status.HTTP_409_CONFLICT, "role: the last active administrator cannot be "
                            "demoted or deactivated; make another administrator first")
    if body.password is not None:
        problem = password_problem(body.password, user.username)
        if problem is not None:
            raise HTTPException(422, f"password: {problem}")
    changes: dict = {}
    if body.role is not None and body.role != user.role:
        changes["role"] = [user.role, body.role]
        user.role = body.role
    if body.is_active is not None and body.is_active != user.is_active:
        changes["is_active"] = [user.is_active, body.is_active]
        user.is_active = body.is_active
    if body.password is not None:
        user.password_hash = _hash(body.password)
        changes["password"] = "changed"
        revoked = users_repo.revoke_user_tokens(db, user.id)
        if revoked:
            changes["tokens_revoked"] = revoked
    ended = body.password is not None or body.is_active is False
    if ended:
        users_repo.delete_user_sessions(db, user.id)
    if changes:
        audit.record(db, "user_changed", user=admin, target=f"user:{user.id}", details=changes,
                     ip=client_ip(request))
    db.commit()
    if ended:
        ctx.hub.revoke("the account was changed by an administrator; log in again", user_id=user.id)
    return user


@router.post("/{user_id}/unlock", response_model=UnlockOut, responses=NOT_FOUND)
def unlock_user(user_id: PathId, admin: AdminUser, request: Request, ctx: ContextDep,
                db: SessionDep) -> UnlockOut:
    """Let log-ins for this account through again at once: forgets its failed log-ins from every address
    (the per-account lock otherwise ends by itself when its window has passed)."""
    user = get_user(user_id, admin, db)
    was_locked = ctx.limiter.unlock(user.username)
    audit.record(db, "user_unlocked", user=admin, target=f"user:{user.id}",
                 details={"username": user.username, "was_locked": was_locked}, ip=client_ip(request))
    db.commit()
    state = "was locked and is unlocked" if was_locked else "was not locked; its failed log-ins are forgotten"
    return UnlockOut(detail=f"{user.username}: the account {state}", was_locked=was_locked)
