"""The WebSocket hub: fans the station's sample batches and events out to the live clients of a session.

``on_samples`` / ``on_event`` are sink methods called from the station client's delivery thread; they hand
the item to the event loop and return at once. Each batch is encoded to JSON once and shared by every
client. Each client has a bounded queue: when a slow client falls behind, its oldest batch is dropped (and
counted in the next message's ``dropped``), so nobody slows anyone else down and everyone sees the newest
data (DESIGN.md section 2). Events have their own queue so that a burst of samples cannot push one out.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import deque
from collections.abc import Mapping
from typing import Any

#: Batches of ~40-50 ms each: 64 of them are about 3 s of data.
CLIENT_QUEUE_BATCHES = 64
CLIENT_QUEUE_EVENTS = 256
#: Lists longer than this are left out of live events (an identification's raw arrays are in the trial).
MAX_EVENT_LIST = 200


def jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays to Python, NaN and infinities to null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    return value


def _slim(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _slim(v) for k, v in value.items()
                if not (isinstance(v, list | tuple) or hasattr(v, "shape")) or len(v) <= MAX_EVENT_LIST}
    return value


class LiveClient:
    def __init__(self, session_id: int) -> None:
        self.session_id = session_id
        self._batches: deque[tuple[str, int]] = deque(maxlen=CLIENT_QUEUE_BATCHES)
        self._events: deque[str] = deque(maxlen=CLIENT_QUEUE_EVENTS)
        self._ready = asyncio.Event()
        self.dropped = 0
        self.sent = 0

    def push_batch(self, text: str, n_samples: int) -> None:
        if len(self._batches) == self._batches.maxlen:
            self.dropped += 1  # deque(maxlen) discards the oldest on append
        self._batches.append((text, n_samples))
        self._ready.set()

    def push_event(self, text: str) -> None:
        self._events.append(text)
        self._ready.set()

    async def next_message(self) -> str:
        while not self._events and not self._batches:
            self._ready.clear()
            await self._ready.wait()
        if self._events:
            return self._events.popleft()
        text, _ = self._batches.popleft()
        self.sent += 1
        if self.dropped:
            # Splice the drop count into the shared text without re-encoding the samples.
            text = f'{{"dropped": {self.dropped}, ' + text[1:]
        return text


class LiveHub:
    """Sink for the station (``on_samples``, ``on_event``) and registry of live clients per session."""

    def __init__(self) -> None:
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: dict[int, set[LiveClient]] = {}
        self.batches_in = 0

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def unbind(self) -> None:
        self._loop = None

    def subscribe(self, session_id: int) -> LiveClient:
        client = LiveClient(session_id)
        self._clients.setdefault(session_id, set()).add(client)
        return client

    def unsubscribe(self, client: LiveClient) -> None:
        clients = self._clients.get(client.session_id)
        if clients is not None:
            clients.discard(client)
            if not clients:
                del self._clients[client.session_id]

    @property
    def client_count(self) -> int:
        return sum(len(c) for c in self._clients.values())

    # -- sink interface: any thread ------------------------------------------------------------------
    def on_samples(self, batch: list[Mapping[str, Any]]) -> None:
        loop = self._loop
        if loop is not None and self._clients:
            loop.call_soon_threadsafe(self._dispatch_samples, batch)

    def on_event(self, event: Mapping[str, Any]) -> None:
        loop = self._loop
        if loop is not None and self._clients:
            loop.call_soon_threadsafe(self._dispatch_event, event)

    # -- on the event loop ---------------------------------------------------------------------------
    def _dispatch_samples(self, batch: list[Mapping[str, Any]]) -> None:
        self.batches_in += 1
        by_session: dict[int, list[Mapping[str, Any]]] = {}
        for record in batch:
            sid = record.get("session_id")
            if sid is not None and int(sid) in self._clients:
                by_session.setdefault(int(sid), []).append(record)
        for sid, records in by_session.items():
            text = json.dumps({"type": "samples", "session_id": sid, "seq_first": int(records[0]["seq"]),
                               "seq_last": int(records[-1]["seq"]), "samples": jsonable(records)},
                              allow_nan=False)
            for client in list(self._clients.get(sid, ())):
                client.push_batch(text, len(records))

    def dispatch_event_now(self, event: Mapping[str, Any]) -> None:
        self._dispatch_event(event)

    def _dispatch_event(self, event: Mapping[str, Any]) -> None:
        sid = event.get("session_id")
        targets = self._clients.get(int(sid), set()) if sid is not None else \
            {c for cs in self._clients.values() for c in cs}  # station-wide events (e-stop) go to all
        if not targets:
            return
        text = json.dumps({"type": "event", "event": jsonable(_slim(event))}, allow_nan=False)
        for client in list(targets):
            client.push_event(text)
