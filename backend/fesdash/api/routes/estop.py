"""The emergency stop over HTTP, and its release.

``POST /api/estop`` needs no credentials and no CSRF token (stopping is always safe) and never waits for
anything (``docs/safety.md``, "The e-stop never waits"). It is answered by ``EstopFastPath``, a plain ASGI
middleware outside everything else of the application: before routing, before any dependency (none runs
in the thread pool, which 200 log-ins can fill), before the body is read or parsed (a 20 MB body, invalid
JSON, ``[]`` or ``text/plain`` all stop just the same). The stop is sent to the control process first;
only then is at most ``MAX_ANNOTATION_BYTES`` of the body read, with a time bound, to annotate the audit
record (``{"source": "button"}``), which is written after the answer, off the event loop, at most once per
source and address every ``AUDIT_INTERVAL_S``.

``POST /api/estop/release`` and ``POST /api/runtime/clear-fault`` (``routes.runtime``) need a logged-in
clinician.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections import OrderedDict
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel
from starlette.types import ASGIApp, Receive, Scope, Send

from fesdash.api.auth.core import client_ip
from fesdash.api.deps import ContextDep, CurrentUser, SessionDep
from fesdash.api.station_calls import call
from fesdash.store.repositories import audit

log = logging.getLogger("fesdash.api")
router = APIRouter(tags=["estop"])

ESTOP_PATH = "/api/estop"
#: What the station is told the stop came from (the body's annotation is read only after the stop).
STATION_SOURCE = "api"
#: How much of the body is read to annotate the audit record, and for how long at most.
MAX_ANNOTATION_BYTES = 4096
ANNOTATION_TIMEOUT_S = 0.5
MAX_SOURCE_CHARS = 64
#: The e-stop is audited at most once per source and address in this interval (what it does is never
#: limited: every request reaches the station); the memory of who was audited when is bounded.
AUDIT_INTERVAL_S = 1.0
AUDIT_MEMORY = 1024
NO_STATION = ("the station's control process is not running: nothing is being stimulated by fesdash; use "
              "the stimulator's own emergency switch")


class EstopOut(BaseModel):
    state: str
    detail: str


class AuditLimiter:
    """Whether an e-stop of ``(source, address)`` is audited now: once per ``interval_s`` each, with a
    bounded memory (the least recently seen keys are forgotten first)."""

    def __init__(self, interval_s: float = AUDIT_INTERVAL_S, memory: int = AUDIT_MEMORY) -> None:
        self.interval_s = interval_s
        self.memory = memory
        self._last: OrderedDict[tuple[str, str], float] = OrderedDict()
        self._lock = threading.Lock()

    def due(self, key: tuple[str, str], now: float | None = None) -> bool:
        now = time.monotonic() if now is None else now
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self.interval_s:
                return False
            self._last[key] = now
            self._last.move_to_end(key)
            while len(self._last) > self.memory:
                self._last.popitem(last=False)
            return True

    def __len__(self) -> int:
        return len(self._last)


def annotation(body: bytes, complete: bool) -> str:
    """The audit record's ``source``: the body's ``source`` string when it is one, else what the body was."""
    if not body:
        return "api"
    if not complete:
        return "api (body too large to read)"
    try:
        data = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        return "api (unreadable body)"
    source = data.get("source") if isinstance(data, dict) else None
    if isinstance(source, str) and source.strip():
        return source.strip()[:MAX_SOURCE_CHARS]
    return "api"


def stop_now(ctx: Any) -> tuple[int, dict]:
    """Send the stop; the HTTP status and body to answer with. Never blocks."""
    station = getattr(ctx, "station", None)
    if station is None:
        return 503, {"detail": NO_STATION}
    try:
        answer = station.estop(STATION_SOURCE)
    except Exception as exc:  # the client's estop never raises; if it did, say so rather than a 500
        log.exception("the e-stop could not be sent")
        return 503, {"detail": f"the e-stop could not be sent ({exc}); use the stimulator's own emergency "
                               "switch now"}
    if isinstance(answer, dict) and answer.get("accepted") is False:
        return 503, {"detail": f"{answer.get('reason') or 'the control process is not running'} Nothing is "
                               "stimulated by fesdash without it; use the stimulator's own emergency switch."}
    return 200, {"state": "estop", "detail": "emergency stop latched; a clinician must release it"}


class EstopFastPath:
    """Answers ``POST /api/estop`` ahead of the whole application (see the module's doc)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self.audits = AuditLimiter()
        self._tasks: set[asyncio.Task] = set()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "POST" or scope["path"].rstrip("/") != ESTOP_PATH:
            await self.app(scope, receive, send)
            return
        ctx = scope["app"].state.context
        code, answer = stop_now(ctx)                    # first, before anything of the request is read
        body, complete = await _read_some(receive)
        data = json.dumps(answer).encode()
        await send({"type": "http.response.start", "status": code,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(data)).encode()),
                                (b"cache-control", b"no-store"), (b"x-content-type-options", b"nosniff")]
                    + ([] if complete else [(b"connection", b"close")])})
        await send({"type": "http.response.body", "body": data})
        source = annotation(body, complete)
        ip = client_ip(Request(scope))
        if code == 200 and self.audits.due((source, ip)):
            task = asyncio.get_running_loop().create_task(asyncio.to_thread(_audit_estop, ctx, source, ip))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)


async def _read_some(receive: Receive) -> tuple[bytes, bool]:
    """Up to ``MAX_ANNOTATION_BYTES`` of the body within ``ANNOTATION_TIMEOUT_S``; whether that was all."""
    chunks: list[bytes] = []
    size = 0
    deadline = time.monotonic() + ANNOTATION_TIMEOUT_S
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return b"".join(chunks), False
        try:
            message = await asyncio.wait_for(receive(), remaining)
        except Exception:  # a timeout, or the body-size limit refusing a huge Content-Length: stopped anyway
            return b"".join(chunks), False
        if message["type"] != "http.request":
            return b"".join(chunks), False       # the client went away; the stop has been sent
        chunk = message.get("body", b"")
        size += len(chunk)
        if size > MAX_ANNOTATION_BYTES:
            return b"", False
        chunks.append(chunk)
        if not message.get("more_body", False):
            return b"".join(chunks), True


def _audit_estop(ctx: Any, source: str, ip: str | None) -> None:
    try:
        with ctx.session_factory() as db:
            audit.record(db, "estop_requested", details={"source": source}, ip=ip)
            db.commit()
    except Exception:  # the stop has been sent; a busy database must not turn it into an error
        log.exception("the e-stop's audit record could not be written")


@router.post("/estop", response_model=EstopOut, responses={503: {"description": "no control process"}})
async def estop(request: Request) -> Any:
    """Emergency stop: zero on the next tick, latched until a clinician releases it. Any body (or none)
    stops; ``{"source": "..."}`` only annotates the audit record.

    On the served application ``EstopFastPath`` answers this path before routing (so this handler is what
    an application without that middleware runs, with the same answer and no body parsing)."""
    from fastapi.responses import JSONResponse

    code, answer = stop_now(request.app.state.context)
    return JSONResponse(answer, status_code=code)


@router.post("/estop/release", responses={409: {"description": "the cause of a fault is still present"}})
def release(user: CurrentUser, ctx: ContextDep, request: Request, db: SessionDep) -> dict:
    """Release the emergency stop (or a fault whose cause is gone). Stimulation does not restart."""
    result = call(ctx, lambda st: st.release_estop(user.username))
    audit.record(db, "estop_release_requested", user=user, ip=client_ip(request))
    db.commit()
    if not isinstance(result, dict):
        raise HTTPException(500, "the station answered the release with no status")
    return {"state": result.get("state", "idle")}
