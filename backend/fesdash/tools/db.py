"""``fesdash db upgrade`` (apply the Alembic migrations) and ``fesdash db backup PATH`` (a consistent copy
of the SQLite database through SQLite's online backup API, safe while the server runs)."""

from __future__ import annotations

import argparse
import sqlite3
import sys
from pathlib import Path

from sqlalchemy.engine import make_url

from fesdash.config import SettingsError, load_settings


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("db", help="migrate or back up the database",
                              description="Database maintenance (FESDASH_DATABASE_URL / FESDASH_DATA_DIR).")
    p.set_defaults(func=lambda args: p.print_help() or 2)
    sub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="apply every migration (before the first start, after updates)")
    up.set_defaults(func=run_upgrade)
    bk = sub.add_parser("backup", help="copy the SQLite database to PATH while it may be in use")
    bk.add_argument("path", type=Path, help="file to write (must not exist)")
    bk.set_defaults(func=run_backup)


def run_upgrade(args: argparse.Namespace) -> int:
    try:
        settings = load_settings()
    except SettingsError as exc:
        print(f"fesdash db upgrade: {exc}", file=sys.stderr)
        return 2
    from fesdash.store import migrate
    from fesdash.store.engine import make_engine

    migrate.upgrade(settings.database_url)
    engine = make_engine(settings.database_url)
    print(f"database {engine.url.render_as_string(hide_password=True)} at revision "
          f"{migrate.current_revision(engine)}")
    engine.dispose()
    return 0


def backup_sqlite(database_url: str, target: Path) -> int:
    """Copy the database to ``target`` with ``sqlite3.Connection.backup``; returns the pages copied."""
    url = make_url(database_url)
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        raise ValueError(f"backup works on a SQLite file database, not {url.get_backend_name()}: "
                         "use the server's own tools (e.g. pg_dump) for PostgreSQL")
    source_path = Path(url.database)
    if not source_path.is_file():
        raise ValueError(f"database file {source_path} does not exist (run `fesdash db upgrade`)")
    if target.exists():
        raise ValueError(f"{target} exists; choose a new file")
    target.parent.mkdir(parents=True, exist_ok=True)
    pages = 0

    def progress(status: int, remaining: int, total: int) -> None:
        nonlocal pages
        pages = total

    src = sqlite3.connect(f"file:{source_path}?mode=ro", uri=True)
    dst = sqlite3.connect(target)
    try:
        src.backup(dst, pages=256, progress=progress)
    finally:
        dst.close()
        src.close()
    return pages


def run_backup(args: argparse.Namespace) -> int:
    try:
        settings = load_settings()
        pages = backup_sqlite(settings.database_url, args.path)
    except (SettingsError, ValueError, sqlite3.Error) as exc:
        print(f"fesdash db backup: {exc}", file=sys.stderr)
        return 2
    print(f"backed up {pages} pages to {args.path}")
    return 0
