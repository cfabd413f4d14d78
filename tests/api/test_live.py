"""The live hub and the WebSocket endpoint: authentication, Origin, sequence numbers, drop-oldest."""

from __future__ import annotations

import asyncio
import json
import threading

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from fesdash.api.hub import CLIENT_QUEUE_BATCHES, LiveHub
from fesdash.api.routes.live import origin_allowed


def _batch(session_id, start, n=4):
    return [{"seq": i, "session_id": str(session_id), "trial_id": "1", "t_s": i * 0.01,
             "force_n": float("nan"),
             "flags": 0} for i in range(start, start + n)]


def test_slow_client_drops_oldest_batches_and_is_told_how_many():
    async def scenario():
        hub = LiveHub()
        hub.bind(asyncio.get_running_loop())
        slow, fast = hub.subscribe(7), hub.subscribe(7)
        other = hub.subscribe(8)
        total = CLIENT_QUEUE_BATCHES + 10
        for k in range(total):
            hub.on_samples(_batch(7, 4 * k))
        await asyncio.sleep(0)  # the call_soon_threadsafe callbacks run
        first = json.loads(await slow.next_message())
        assert first["dropped"] == 10 and first["seq_first"] == 40  # the 10 oldest went, the newest stayed
        assert first["samples"][0]["force_n"] is None  # NaN is null: valid JSON for the browser
        seqs = [first["seq_first"]]
        while slow.pending_batches:
            seqs.append(json.loads(await slow.next_message())["seq_first"])
        assert seqs == [4 * k for k in range(10, total)]
        assert fast.dropped == 10 and other.pending_batches == 0
        hub.on_event({"kind": "estop", "session_id": None, "trial_id": None, "t_s": 1.0, "reason": "x",
                      "result": {"u": list(range(5000))}})
        await asyncio.sleep(0)
        event = json.loads(await other.next_message())
        assert event["type"] == "event" and event["event"]["kind"] == "estop"
        assert "u" not in event["event"]["result"]

    asyncio.run(scenario())


@pytest.mark.parametrize(("origin", "host", "extra", "ok"), [
    (None, "127.0.0.1:8000", "", True),
    ("http://127.0.0.1:8000", "127.0.0.1:8000", "", True),
    ("http://evil.example", "127.0.0.1:8000", "", False),
    ("https://fes.clinic", "127.0.0.1:8000", "https://fes.clinic", True),
])
def test_origin_check(origin, host, extra, ok):
    assert origin_allowed(origin, host, extra) is ok


def _session(api, clinician):
    from fesdash.store.repositories import sessions as srepo

    pid = clinician.post("/api/participants", json={"code": "P1"}).json()["id"]
    with api.ctx.session_factory() as db:
        s = srepo.create_session(db, pid, "virtual", None, None)
        db.commit()
        return s.id


def test_websocket_needs_credentials_and_a_good_origin(api, clinician):
    sid = _session(api, clinician)
    anonymous = TestClient(api.app)
    with pytest.raises(WebSocketDisconnect) as info, anonymous.websocket_connect(f"/api/sessions/{sid}/live"):
        pass
    assert info.value.code == 1008
    with pytest.raises(WebSocketDisconnect), clinician.websocket_connect(
            f"/api/sessions/{sid}/live", headers={"Origin": "http://evil.example"}):
        pass
    with pytest.raises(WebSocketDisconnect), clinician.websocket_connect("/api/sessions/999/live"):
        pass


def test_websocket_streams_every_sequence_number_in_order(api, clinician):
    sid = _session(api, clinician)
    with clinician.websocket_connect(f"/api/sessions/{sid}/live",
                                     headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_json() == {"type": "hello", "session_id": sid}

        def publish():  # as the station's delivery thread does
            for k in range(25):
                api.ctx.hub.on_samples(_batch(sid, 4 * k) + _batch(sid + 1, 1000 + k))

        t = threading.Thread(target=publish)
        t.start()
        t.join()
        seqs = []
        while len(seqs) < 100:
            msg = ws.receive_json()
            assert msg["type"] == "samples" and msg["session_id"] == sid and "dropped" not in msg
            seqs.extend(s["seq"] for s in msg["samples"])
        assert seqs == list(range(100))


def test_live_stream_of_a_real_trial_has_every_sequence_number_in_order(station_api):
    station_api.make_user("ann")
    c = station_api.login("ann")
    pid = c.post("/api/participants", json={"code": "LIVE"}).json()["id"]
    sid = c.post("/api/sessions", json={"participant_id": pid}).json()["id"]
    with c.websocket_connect(f"/api/sessions/{sid}/live", headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "hello"
        r = c.post(f"/api/sessions/{sid}/max-voltage-test", json={"start": 50, "step": 20,
                                                                   "step_duration_s": 0.5})
        trial_id = r.json()["trial_id"]   # an int everywhere, in the samples too
        seqs, kinds = [], []
        for _ in range(10_000):  # bounded: the trial is a few hundred ticks
            msg = ws.receive_json()
            if msg["type"] == "samples":
                assert "dropped" not in msg
                seqs.extend(s["seq"] for s in msg["samples"] if s["trial_id"] == trial_id)
            else:
                kinds.append(msg["event"]["kind"])
                if msg["event"]["kind"] in ("procedure_finished", "procedure_aborted"):
                    break
    assert "procedure_started" in kinds and kinds[-1] == "procedure_finished"
    assert len(seqs) > 100 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    from .conftest import wait_trial

    assert wait_trial(c, int(trial_id))["status"] == "completed"
    stored = c.get(f"/api/trials/{trial_id}/samples?format=json").json()["samples"]["seq"]
    assert stored == seqs  # the stream and the store hold the same records
