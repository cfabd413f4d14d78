"""Engine and session setup: SQLite in WAL with foreign keys on and a busy timeout (DESIGN.md s. 4)."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import Engine, create_engine, event, inspect
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

#: How long a writer waits for SQLite's lock before failing (the recorder and the API write concurrently).
BUSY_TIMEOUT_MS = 5000


class StoreNotMigrated(RuntimeError):
    """The database has no schema, or an old one; the message says which command fixes it."""


def make_engine(database_url: str) -> Engine:
    url = make_url(database_url)
    if url.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    if url.database and url.database != ":memory:":
        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000})

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_connection, _record) -> None:  # noqa: ANN001
        cur = dbapi_connection.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        cur.execute("PRAGMA synchronous=NORMAL")  # durable at each WAL checkpoint, safe against app crashes
        cur.close()

    return engine


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def check_migrated(engine: Engine) -> None:
    """Refuse to run on a database that is not at the newest migration (DESIGN.md section 4)."""
    from fesdash.store.migrate import current_revision, head_revision

    head = head_revision()
    current = current_revision(engine)
    if current != head:
        where = engine.url.render_as_string(hide_password=True)
        state = "has no schema" if current is None and not inspect(engine).get_table_names() else \
            f"is at revision {current}, not {head}"
        raise StoreNotMigrated(f"the database {where} {state}; run `fesdash db upgrade` first")


def prepare_database(database_url: str) -> str | None:
    """At ``fesdash serve``: a brand-new, empty database is created at the newest schema (first start, also
    in the container); a database with tables that is not at the newest migration is refused (it is never
    altered behind the operator's back: ``fesdash db upgrade`` does that, after a backup). Returns a note
    to print when it created the schema."""
    from fesdash.store import migrate

    engine = make_engine(database_url)
    try:
        if not inspect(engine).get_table_names():
            migrate.upgrade(database_url)
            return f"created the database schema (revision {migrate.head_revision()})"
        check_migrated(engine)
        return None
    finally:
        engine.dispose()
