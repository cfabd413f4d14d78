"""``fesdash user create NAME --role admin|clinician --password-stdin``: an account from the station's shell.

The password is read from standard input (never from the command line, where ``ps`` would show it).
"""

from __future__ import annotations

import argparse
import sys

from fesdash.config import SettingsError, load_settings

MIN_PASSWORD_LENGTH = 8


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("user", help="manage accounts", description="Manage dashboard accounts.")
    p.set_defaults(func=lambda args: p.print_help() or 2)
    sub = p.add_subparsers(dest="user_command", metavar="ACTION", required=True)
    c = sub.add_parser("create", help="create an account")
    c.add_argument("name", help="user name")
    c.add_argument("--role", choices=("admin", "clinician"), required=True)
    c.add_argument("--password-stdin", action="store_true", required=True,
                   help="read the password from standard input (one line)")
    c.set_defaults(func=run_create)


def run_create(args: argparse.Namespace) -> int:
    password = sys.stdin.readline().rstrip("\r\n")
    if len(password) < MIN_PASSWORD_LENGTH:
        print(f"fesdash user create: password: must be at least {MIN_PASSWORD_LENGTH} characters",
              file=sys.stderr)
        return 2
    name = args.name.strip()
    if not name or len(name) > 64:
        print("fesdash user create: NAME: must be 1 to 64 characters", file=sys.stderr)
        return 2
    try:
        settings = load_settings()
    except SettingsError as exc:
        print(f"fesdash user create: {exc}", file=sys.stderr)
        return 2
    from fesdash.api.auth.passwords import hash_password
    from fesdash.store.engine import StoreNotMigrated, check_migrated, make_engine, make_session_factory
    from fesdash.store.repositories import audit
    from fesdash.store.repositories import users as users_repo

    engine = make_engine(settings.database_url)
    try:
        check_migrated(engine)
        with make_session_factory(engine)() as db:
            user = users_repo.create_user(db, name, hash_password(password), args.role)
            audit.record(db, "user_created", target=f"user:{user.id}",
                         details={"username": name, "role": args.role, "via": "cli"})
            db.commit()
    except (StoreNotMigrated, users_repo.DuplicateError) as exc:
        print(f"fesdash user create: {exc}", file=sys.stderr)
        return 2
    finally:
        engine.dispose()
    print(f"created {args.role} {name!r}")
    return 0
