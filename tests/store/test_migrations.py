"""The Alembic migrations build exactly the schema of the models, on an empty database."""

from __future__ import annotations

import sqlite3

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from fesdash.store import migrate
from fesdash.store.engine import StoreNotMigrated, check_migrated, make_engine
from fesdash.store.models import Base
from tests.databases import BACKENDS, fresh_database


@pytest.fixture(params=BACKENDS)
def url(request, tmp_path):
    """An empty database: a SQLite file, then a PostgreSQL database (tests/databases.py)."""
    with fresh_database(request.param, tmp_path) as url:
        yield url


def test_upgrade_on_empty_database_creates_every_table(url):
    migrate.upgrade(url)
    engine = make_engine(url)
    tables = set(inspect(engine).get_table_names())
    assert set(Base.metadata.tables) <= tables
    assert migrate.current_revision(engine) == migrate.head_revision()
    check_migrated(engine)  # does not raise


def test_autogenerate_finds_no_difference(url):
    migrate.upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True, "render_as_batch": True})
        diff = compare_metadata(ctx, Base.metadata)
    assert diff == []


def test_unmigrated_database_is_refused_naming_the_command(url):
    engine = make_engine(url)
    with pytest.raises(StoreNotMigrated, match="fesdash db upgrade"):
        check_migrated(engine)


def test_sqlite_pragmas_wal_foreign_keys_busy_timeout(tmp_path):
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    migrate.upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 5000
    # A plain connection confirms WAL is persistent in the file itself.
    raw = sqlite3.connect(tmp_path / "db.sqlite3")
    assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    raw.close()


def test_downgrade_to_base_and_back(url):
    from alembic import command

    migrate.upgrade(url)
    command.downgrade(migrate.alembic_config(url), "base")
    engine = make_engine(url)
    assert not (set(Base.metadata.tables) & set(inspect(engine).get_table_names()))
    migrate.upgrade(url)
    assert migrate.current_revision(engine) == migrate.head_revision()
