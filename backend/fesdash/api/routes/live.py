"""``WS /api/sessions/{id}/live``: the session's sample batches (with sequence numbers) and events.

Authenticated like REST (the session cookie, or ``Authorization: Bearer``), with the ``Origin`` checked
against the server's own host and ``FESDASH_ALLOWED_ORIGINS`` (a browser always sends one; a script
without an Origin is accepted on its credentials alone).
"""

from __future__ import annotations

import asyncio
from urllib.parse import urlsplit

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect, status
from starlette.concurrency import run_in_threadpool

from fesdash.api.auth.core import authenticate
from fesdash.api.schemas.common import MAX_ID

router = APIRouter(tags=["live"])


def origin_allowed(origin: str | None, host: str | None, allowed: str) -> bool:
    if origin is None:
        return True
    extra = {o.strip().rstrip("/") for o in allowed.split(",") if o.strip()}
    if origin.rstrip("/") in extra:
        return True
    return host is not None and urlsplit(origin).netloc == host


@router.websocket("/sessions/{session_id}/live")
async def live(websocket: WebSocket, session_id: int) -> None:
    ctx = websocket.app.state.context
    if not 1 <= session_id <= MAX_ID:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=f"no session {session_id}")
        return
    if not origin_allowed(websocket.headers.get("origin"), websocket.headers.get("host"),
                          ctx.settings.allowed_origins):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="origin not allowed")
        return

    def _check() -> bool:
        from fesdash.store.repositories import sessions as sessions_repo

        with ctx.session_factory() as db:
            authenticate(db, ctx.settings, websocket.headers, websocket.cookies, None)
            return sessions_repo.get_session(db, session_id) is not None

    try:
        exists = await run_in_threadpool(_check)
    except HTTPException as exc:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=str(exc.detail)[:120])
        return
    if not exists:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=f"no session {session_id}")
        return
    await websocket.accept()
    client = ctx.hub.subscribe(session_id)
    sender = asyncio.create_task(_send(websocket, client))
    try:
        while True:  # the client may send anything (pings); a disconnect ends the loop
            await websocket.receive_text()
    except WebSocketDisconnect:
        pass
    finally:
        ctx.hub.unsubscribe(client)
        sender.cancel()


async def _send(websocket: WebSocket, client) -> None:  # noqa: ANN001
    try:
        await websocket.send_text(f'{{"type": "hello", "session_id": {client.session_id}}}')
        while True:
            await websocket.send_text(await client.next_message())
    except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError):
        return
