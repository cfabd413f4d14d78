"""The databases the store is tested on: a SQLite file always, and PostgreSQL ("works on PostgreSQL by
URL"): a fresh database per test on the server of ``FESDASH_TEST_POSTGRES_URL`` (default: the one
``.ci/ensure-postgres`` sets up). Without a server the PostgreSQL cases skip with the reason; with
``CI=true`` they fail instead."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from sqlalchemy import create_engine
from sqlalchemy.engine import make_url

POSTGRES_ENV = "FESDASH_TEST_POSTGRES_URL"
DEFAULT_POSTGRES_URL = "postgresql+psycopg://fesdash:fesdash@127.0.0.1:5432/postgres"
BACKENDS = ("sqlite", "postgresql")


def _unavailable(reason: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"PostgreSQL store tests cannot run: {reason} (CI runs them; see .ci/ensure-postgres)")
    pytest.skip(f"PostgreSQL store tests skipped: {reason} (set {POSTGRES_ENV} or run as root: "
                ".ci/ensure-postgres)")


@contextmanager
def fresh_database(kind: str, tmp_path: Path) -> Iterator[str]:
    """The URL of an empty database of ``kind``, removed afterwards."""
    if kind == "sqlite":
        yield f"sqlite:///{tmp_path / 'db.sqlite3'}"
        return
    server = make_url(os.environ.get(POSTGRES_ENV) or DEFAULT_POSTGRES_URL)
    admin = create_engine(server, isolation_level="AUTOCOMMIT")
    name = f"fesdash_test_{uuid.uuid4().hex[:12]}"
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    except Exception as exc:  # noqa: BLE001  no server, no driver, no rights: said in the skip/fail
        admin.dispose()
        _unavailable(f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    try:
        yield server.set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.dispose()
