from __future__ import annotations

import pytest
from sqlalchemy.exc import IntegrityError

from fesdash.store.models import Trial
from fesdash.store.repositories import audit, participants, sessions, trials, users


def test_users_unique_and_roles(session_factory):
    with session_factory() as db:
        u = users.create_user(db, "ann", "h", "admin")
        assert users.get_user_by_name(db, "ann").id == u.id
        with pytest.raises(users.DuplicateError, match="username"):
            users.create_user(db, "ann", "h", "clinician")
        with pytest.raises(ValueError, match="role"):
            users.create_user(db, "bob", "h", "root")
        assert users.count_users(db) == 1 and users.count_active_admins(db) == 1


def test_participant_delete_cascades_to_everything(session_factory):
    with session_factory() as db:
        p = participants.create_participant(db, "P9", identity={"full_name": "Real Name"}, side="left")
        s = sessions.create_session(db, p.id, "virtual", {"tau": 0.1}, None)
        t = trials.create_trial(db, s.id, "tracking", {}, None)
        trials.add_chunk(db, t.id, [{"seq": 0, "t_s": 0.0}])
        trials.add_event(db, t.id, "clamp", 0.0, "ceiling", {})
        m = participants.add_model(db, p.id, s.id, t.id, "full", {"tau": 0.1}, {})
        m2 = participants.add_model(db, p.id, s.id, t.id, "irc", {"tau": 0.1}, {})
        assert (m.version, m2.version) == (1, 2)
        assert participants.latest_session_model(db, s.id).id == m2.id
        assert db.get(Trial, t.id).clamp_count == 1
        db.commit()
        participants.delete_participant(db, p)
        db.commit()
        from sqlalchemy import func, select

        from fesdash.store.models import (
            ClinicalSession,
            IdentifiedModel,
            ParticipantIdentity,
            SampleChunk,
            TrialEvent,
        )
        for model in (ClinicalSession, Trial, SampleChunk, TrialEvent, IdentifiedModel, ParticipantIdentity):
            assert db.scalar(select(func.count()).select_from(model)) == 0, model


def test_foreign_keys_are_enforced(session_factory):
    with session_factory() as db, pytest.raises(IntegrityError):
        sessions.create_session(db, 12345, "virtual", None, None)


def test_pain_rating_check_constraint(session_factory):
    with session_factory() as db:
        p = participants.create_participant(db, "P1")
        s = sessions.create_session(db, p.id, "virtual", None, None)
        t = trials.create_trial(db, s.id, "tracking", {}, None)
        db.commit()
        t.pain_rating = 11
        with pytest.raises(IntegrityError):
            db.commit()


def test_list_trials_filters_and_paginates(session_factory):
    with session_factory() as db:
        p1 = participants.create_participant(db, "A")
        p2 = participants.create_participant(db, "B")
        s1 = sessions.create_session(db, p1.id, "virtual", None, None)
        s2 = sessions.create_session(db, p2.id, "virtual", None, None)
        for _ in range(5):
            trials.create_trial(db, s1.id, "tracking", {}, None)
        trials.create_trial(db, s2.id, "identification", {}, None)
        db.commit()
        rows, total = trials.list_trials(db, participant_id=p1.id, limit=2, offset=1)
        assert total == 5 and len(rows) == 2 and rows[0].id > rows[1].id
        rows, total = trials.list_trials(db, kind="identification")
        assert total == 1 and rows[0].session_id == s2.id
        rows, total = participants.list_participants(db, search="b")
        assert [r.code for r in rows] == ["B"] and total == 1


def test_audit_is_recorded_newest_first(session_factory):
    with session_factory() as db:
        u = users.create_user(db, "ann", "h", "admin")
        audit.record(db, "login", user=u, ip="127.0.0.1")
        audit.record(db, "estop", details={"source": "cli"})
        db.commit()
        rows, total = audit.list_events(db)
        assert total == 2 and [r.action for r in rows] == ["estop", "login"] and rows[1].username == "ann"
