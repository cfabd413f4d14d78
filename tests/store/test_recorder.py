from __future__ import annotations

import numpy as np
import pytest

from fesdash.store.recorder import Recorder
from fesdash.store.repositories import participants, sessions, trials


@pytest.fixture()
def trial_id(session_factory):
    with session_factory() as db:
        p = participants.create_participant(db, "P01")
        s = sessions.create_session(db, p.id, "virtual", None, None)
        t = trials.create_trial(db, s.id, "tracking", {"duration_s": 3}, None)
        db.commit()
        return t.id


def _batch(trial_id, start, n, period=0.01):
    return [{"seq": i, "session_id": 1, "trial_id": trial_id, "t_s": i * period, "reference_n": 1.0,
             "force_n": float(i), "force_x_n": 0.0, "force_y_n": 0.0, "force_z_n": float(i), "command": 2.0,
             "stimulation": 2.0, "z1": 0.0, "z2": 0.0, "z3": 0.0, "flags": 0}
            for i in range(start, start + n)]


def test_every_sample_is_kept_in_chunks_of_at_most_half_a_second(session_factory, trial_id):
    seen = []
    rec = Recorder(session_factory, after_event=lambda db, ev: seen.append(
        (ev["kind"], trials.count_samples(db, trial_id))))
    rec.start()
    for start in range(0, 300, 5):  # 3 s at 100 Hz in 50 ms batches
        rec.on_samples(_batch(trial_id, start, 5))
    rec.on_samples([{**_batch(None, 0, 1)[0], "trial_id": None}])  # idle samples are not kept
    rec.on_event({"kind": "procedure_finished", "session_id": 1, "trial_id": trial_id, "t_s": 3.0,
                  "reason": None, "result": {"x": 1}, "clamps": np.int64(2)})
    assert rec.wait_idle()
    rec.stop()
    # The event's reaction saw every sample already on disk.
    assert seen == [("procedure_finished", 300)]
    with session_factory() as db:
        samples = trials.read_samples(db, trial_id)
        assert list(samples["seq"]) == list(range(300))
        assert np.allclose(samples["force_n"], np.arange(300))
        from sqlalchemy import select

        from fesdash.store.models import SampleChunk
        chunks = list(db.scalars(select(SampleChunk).where(SampleChunk.trial_id == trial_id)))
        assert len(chunks) >= 6
        assert all(c.t_last_s - c.t_first_s < 0.5 for c in chunks)
        assert sum(c.n_samples for c in chunks) == 300
        events = trials.list_events(db, trial_id)
        assert [e.kind for e in events] == ["procedure_finished"] and events[0].data == {"clamps": 2}


def test_partial_chunks_are_flushed_on_a_wall_clock_interval(session_factory, trial_id):
    rec = Recorder(session_factory, flush_interval_s=0.05)
    rec.start()
    rec.on_samples(_batch(trial_id, 0, 3))
    import time

    deadline = time.monotonic() + 5
    count = 0
    while time.monotonic() < deadline and count < 3:
        time.sleep(0.02)  # waits for the writer thread, not for simulated time
        with session_factory() as db:
            count = trials.count_samples(db, trial_id)
    rec.stop()
    assert count == 3


def test_interrupted_trials_keep_their_samples(session_factory, trial_id):
    rec = Recorder(session_factory)
    rec.start()
    rec.on_samples(_batch(trial_id, 0, 120))
    rec.wait_idle()
    rec.stop()
    with session_factory() as db:
        assert trials.mark_interrupted(db, "the server stopped during the trial") == [trial_id]
        db.commit()
    with session_factory() as db:
        t = trials.get_trial(db, trial_id)
        assert t.status == "interrupted" and t.sample_count == 120 and "server" in t.reason
