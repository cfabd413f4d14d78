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
        while slow._batches:
            seqs.append(json.loads(await slow.next_message())["seq_first"])
        assert seqs == [4 * k for k in range(10, total)]
        assert fast.dropped == 10 and other._batches == deque_empty()
        hub.on_event({"kind": "estop", "session_id": None, "trial_id": None, "t_s": 1.0, "reason": "x",
                      "result": {"u": list(range(5000))}})
        await asyncio.sleep(0)
        event = json.loads(await other.next_message())
        assert event["type"] == "event" and event["event"]["kind"] == "estop"
        assert "u" not in event["event"]["result"]

    asyncio.run(scenario())


def deque_empty():
    from collections import deque

    return deque(maxlen=CLIENT_QUEUE_BATCHES)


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
