from __future__ import annotations

import pytest

from fesdash.store import migrate
from fesdash.store.engine import make_engine, make_session_factory


@pytest.fixture()
def db_url(tmp_path):
    url = f"sqlite:///{tmp_path / 'store.sqlite3'}"
    migrate.upgrade(url)
    return url


@pytest.fixture()
def session_factory(db_url):
    engine = make_engine(db_url)
    yield make_session_factory(engine)
    engine.dispose()
