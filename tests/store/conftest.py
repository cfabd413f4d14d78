from __future__ import annotations

import pytest

from fesdash.store import migrate
from fesdash.store.engine import make_engine, make_session_factory
from tests.databases import BACKENDS, fresh_database


@pytest.fixture(params=BACKENDS)
def db_url(request, tmp_path):
    """A migrated, empty database: a SQLite file, then a PostgreSQL database (tests/databases.py)."""
    with fresh_database(request.param, tmp_path) as url:
        migrate.upgrade(url)
        yield url


@pytest.fixture()
def session_factory(db_url):
    engine = make_engine(db_url)
    yield make_session_factory(engine)
    engine.dispose()
