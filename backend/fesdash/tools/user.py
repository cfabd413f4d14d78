"""``fesdash user create NAME --role admin|clinician --password-stdin``: an account from the station's shell.

The password is read from standard input (never from the command line, where ``ps`` would show it).
"""

from __future__ import annotations

import argparse
import re
import sys

from fesdash.config import SettingsError, load_settings

#: The API's rule for user names (api/schemas/auth.py): ASCII, so that names compare alike without regard
#: to case in Python, SQLite and PostgreSQL.
USERNAME = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")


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
    from fesdash.api.auth.passwords import password_problem

    password = sys.stdin.readline().rstrip("\r\n")
    name = args.name.strip()
    if not USERNAME.match(name):
        print("fesdash user create: NAME: must be 1 to 64 characters of letters, digits and _ . @ -",
              file=sys.stderr)
        return 2
    problem = password_problem(password, name)
    if problem is not None:
        print(f"fesdash user create: password: {problem}", file=sys.stderr)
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
