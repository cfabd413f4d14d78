"""Trial and session ids are never handed out twice (a reused trial id once let a station's samples land
under a trial that had been deleted), and the migration that makes it so keeps every row and reference of
an existing database (docs/safety.md, "No stimulation goes unrecorded")."""

from __future__ import annotations

import pytest
from sqlalchemy import text

from alembic import command
from fesdash.store import migrate
from fesdash.store.engine import make_engine, make_session_factory
from fesdash.store.models import Trial
from fesdash.store.repositories import participants, trials
from fesdash.store.repositories import sessions as sessions_repo
from tests.databases import BACKENDS, fresh_database

RECORDS = [{"seq": i, "t_s": i * 0.01, "reference_n": 1.0, "force_n": 0.5, "stimulation": 10.0, "flags": 0}
           for i in range(5)]


@pytest.fixture(params=BACKENDS)
def url(request, tmp_path):
    with fresh_database(request.param, tmp_path) as url:
        yield url


def _session_with_trials(db, n: int) -> tuple[int, list[int]]:
    p = participants.create_participant(db, "P-001")
    s = sessions_repo.create_session(db, p.id, "virtual", None, None)
    db.flush()
    ids = []
    for _ in range(n):
        t = trials.create_trial(db, s.id, "tracking", {}, None)
        db.flush()
        trials.add_chunk(db, t.id, RECORDS)
        trials.add_event(db, t.id, "procedure_started", 0.0, None, {})
        ids.append(t.id)
    db.commit()
    return s.id, ids


def test_a_deleted_trials_id_is_not_given_to_the_next_trial(url):
    migrate.upgrade(url)
    factory = make_session_factory(make_engine(url))
    with factory() as db:
        session_id, ids = _session_with_trials(db, 3)
        db.delete(db.get(Trial, ids[-1]))       # the highest id: SQLite without AUTOINCREMENT reuses it
        db.commit()
        again = trials.create_trial(db, session_id, "tracking", {}, None)
        db.commit()
        assert again.id > ids[-1]


def test_the_migration_keeps_every_row_and_reference(tmp_path):
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    migrate.upgrade(url, "0002")
    engine = make_engine(url)
    factory = make_session_factory(engine)
    with factory() as db:
        _, ids = _session_with_trials(db, 3)
    with engine.connect() as conn:
        before = {t: conn.execute(text(f"SELECT count(*) FROM {t}")).scalar()
                  for t in ("clinical_sessions", "trials", "sample_chunks", "trial_events")}
    engine.dispose()
    migrate.upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        after = {t: conn.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in before}
        assert after == before and before["sample_chunks"] == 3     # nothing cascaded away
        assert conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall() == []
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        sql = conn.execute(text("SELECT sql FROM sqlite_master WHERE name = 'trials'")).scalar()
        assert "AUTOINCREMENT" in sql.upper() and "'refused'" in sql
    factory = make_session_factory(engine)
    with factory() as db:
        trial = db.get(Trial, ids[0])
        trials.finish_trial(db, trial, "refused", reason="The inputs are not ready.")
        db.commit()
        assert trials.read_samples(db, ids[1])["force_n"].tolist() == [0.5] * 5
    engine.dispose()
    command.downgrade(migrate.alembic_config(url), "0002")   # and back: refused -> aborted, nothing lost
    engine = make_engine(url)
    with engine.connect() as conn:
        status = conn.execute(text("SELECT status FROM trials WHERE id = :i"), {"i": ids[0]}).scalar()
        assert status == "aborted"
        assert conn.execute(text("SELECT count(*) FROM sample_chunks")).scalar() == 3
    engine.dispose()
