"""The WebSocket hub: fans the station's sample batches and events out to the live clients of a session.

``on_samples`` / ``on_event`` are sink methods called from the station client's delivery thread: there each
batch is encoded to JSON once (off the event loop) and handed to every client's event loop with
``call_soon_threadsafe``; they return at once.

Each client has a bounded queue: when a slow client falls behind, its oldest batch is dropped (and
counted in the next message's ``dropped``), so nobody slows anyone else down and everyone sees the newest
data (DESIGN.md section 2). Events keep their place in the order and are never pushed out by samples.

Each client also remembers whose credentials opened it (user, log-in session or API token): ``revoke``
ends the clients of a user who logged out, whose token was revoked, or whose account was deactivated or
given a new password, at once (the WebSocket endpoint also re-checks the credentials periodically, for
changes made elsewhere: timeouts, another process).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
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


@dataclass(frozen=True)
class Credentials:
    """Whose credentials opened a live client: the user and the log-in session or API token."""

    user_id: int | None = None
    auth_session_id: str | None = None
    api_token_id: int | None = None


class ClientRevoked(Exception):  # noqa: N818  (an end, not an error of the program)
    """The client's credentials are no longer valid; ``reason`` goes into the close frame."""


class LiveClient:
    """One WebSocket's queue: batches and events in the order they happened; when more than
    ``CLIENT_QUEUE_BATCHES`` batches wait, the oldest batch is dropped (events are kept, up to
    ``CLIENT_QUEUE_EVENTS``)."""

    def __init__(self, session_id: int, loop: asyncio.AbstractEventLoop,
                 credentials: Credentials | None = None) -> None:
        self.session_id = session_id
        self.loop = loop
        self.credentials = credentials or Credentials()
        self._items: deque[tuple[bool, str]] = deque()  # (is_batch, text)
        self._batches = 0
        self._ready = asyncio.Event()
        self.dropped = 0
        self.sent = 0
        self.revoked: str | None = None

    def revoke(self, reason: str) -> None:
        """End the client: its next ``next_message`` raises :class:`ClientRevoked` (on its own loop)."""
        if self.revoked is None:
            self.revoked = reason
        self._ready.set()

    @property
    def pending_batches(self) -> int:
        return self._batches

    def _drop_oldest(self, batch: bool) -> None:
        for i, (is_batch, _) in enumerate(self._items):
            if is_batch == batch:
                del self._items[i]
                if batch:
                    self._batches -= 1
                    self.dropped += 1
                return

    def push_batch(self, text: str, n_samples: int = 0) -> None:
        if self._batches >= CLIENT_QUEUE_BATCHES:
            self._drop_oldest(batch=True)
        self._items.append((True, text))
        self._batches += 1
        self._ready.set()

    def push_event(self, text: str) -> None:
        if len(self._items) - self._batches >= CLIENT_QUEUE_EVENTS:
            self._drop_oldest(batch=False)
        self._items.append((False, text))
        self._ready.set()

    async def next_message(self) -> str:
        while not self._items or self.revoked is not None:
            if self.revoked is not None:
                raise ClientRevoked(self.revoked)
            self._ready.clear()
            await self._ready.wait()
        is_batch, text = self._items.popleft()
        if not is_batch:
            return text
        self._batches -= 1
        self.sent += 1
        if self.dropped:
            # Splice the drop count into the shared text without re-encoding the samples.
            text = f'{{"dropped": {self.dropped}, ' + text[1:]
        return text


class LiveHub:
    """Sink for the station (``on_samples``, ``on_event``) and registry of live clients per session."""

    def __init__(self) -> None:
        self._clients: dict[int, set[LiveClient]] = {}
        self._lock = threading.Lock()
        self.batches_in = 0

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:  # kept for the app's lifespan; clients bind
        return None

    def unbind(self) -> None:
        with self._lock:
            self._clients.clear()

    def subscribe(self, session_id: int, credentials: Credentials | None = None) -> LiveClient:
        """A client on the calling coroutine's event loop."""
        client = LiveClient(session_id, asyncio.get_running_loop(), credentials)
        with self._lock:
            self._clients.setdefault(session_id, set()).add(client)
        return client

    def unsubscribe(self, client: LiveClient) -> None:
        with self._lock:
            clients = self._clients.get(client.session_id)
            if clients is not None:
                clients.discard(client)
                if not clients:
                    del self._clients[client.session_id]

    def revoke(self, reason: str, *, user_id: int | None = None, auth_session_id: str | None = None,
               api_token_id: int | None = None) -> int:
        """End every client opened with these credentials (any one given matches); thread-safe. Returns
        how many were told."""
        with self._lock:
            clients = [c for cs in self._clients.values() for c in cs]
        hit = [c for c in clients
               if (user_id is not None and c.credentials.user_id == user_id)
               or (auth_session_id is not None and c.credentials.auth_session_id == auth_session_id)
               or (api_token_id is not None and c.credentials.api_token_id == api_token_id)]
        for client in hit:
            _call(client, client.revoke, reason)
        return len(hit)

    @property
    def client_count(self) -> int:
        with self._lock:
            return sum(len(c) for c in self._clients.values())

    def _targets(self, session_id: int | None) -> list[LiveClient]:
        with self._lock:
            if session_id is None:  # station-wide events (e-stop without a session) go to everyone
                return [c for cs in self._clients.values() for c in cs]
            return list(self._clients.get(session_id, ()))

    # -- sink interface: called from the station client's delivery thread ------------------------------
    def on_samples(self, batch: list[Mapping[str, Any]]) -> None:
        if not self._clients:
            return
        self.batches_in += 1
        by_session: dict[int, list[Mapping[str, Any]]] = {}
        for record in batch:
            sid = record.get("session_id")
            if sid is not None:
                by_session.setdefault(int(sid), []).append(record)
        for sid, records in by_session.items():
            targets = self._targets(sid)
            if not targets:
                continue
            text = json.dumps({"type": "samples", "session_id": sid, "seq_first": int(records[0]["seq"]),
                               "seq_last": int(records[-1]["seq"]), "samples": jsonable(records)},
                              allow_nan=False)
            for client in targets:
                _call(client, client.push_batch, text, len(records))

    def on_event(self, event: Mapping[str, Any]) -> None:
        if not self._clients:
            return
        sid = event.get("session_id")
        targets = self._targets(int(sid) if sid is not None else None)
        if not targets:
            return
        text = json.dumps({"type": "event", "event": jsonable(_slim(event))}, allow_nan=False)
        for client in targets:
            _call(client, client.push_event, text)


def _call(client: LiveClient, fn: Any, *args: Any) -> None:
    with contextlib.suppress(RuntimeError):  # the client's loop has closed: it is going away
        client.loop.call_soon_threadsafe(fn, *args)
