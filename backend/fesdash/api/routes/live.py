"""``WS /api/sessions/{id}/live``: the session's sample batches (with sequence numbers) and events.

Authenticated like REST (the session cookie, or ``Authorization: Bearer``), with the ``Origin`` checked
against the server's own host and ``FESDASH_ALLOWED_ORIGINS`` (a browser always sends one; a script
without an Origin is accepted on its credentials alone).

The stream ends (close code 1008, with the reason) when its credentials end: at once when the user logs
out, the token is revoked, or the account is deactivated or given a new password in this server
(``LiveHub.revoke``), and within ``RECHECK_S`` for anything else (a timed-out log-in, a change made by
another process), by re-checking the credentials without counting that as activity.
"""

from __future__ import annotations

import asyncio
import contextlib
from urllib.parse import urlsplit

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect, status
from starlette.concurrency import run_in_threadpool

from fesdash.api.auth.core import Principal, authenticate
from fesdash.api.hub import ClientRevoked, Credentials, LiveClient
from fesdash.api.schemas.common import MAX_ID

router = APIRouter(tags=["live"])
#: Seconds between re-checks of an open stream's credentials.
RECHECK_S = 10.0
ENDED = "the log-in has ended; log in again"


def credentials_of(principal: Principal) -> Credentials:
    return Credentials(principal.user.id,
                       principal.auth_session.id if principal.auth_session is not None else None,
                       principal.api_token.id if principal.api_token is not None else None)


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

    def _check() -> tuple[bool, Credentials]:
        from fesdash.store.repositories import sessions as sessions_repo

        with ctx.session_factory() as db:
            principal = authenticate(db, ctx.settings, websocket.headers, websocket.cookies, None)
            return sessions_repo.get_session(db, session_id) is not None, credentials_of(principal)

    def _still_valid() -> bool:
        with ctx.session_factory() as db:
            try:
                authenticate(db, ctx.settings, websocket.headers, websocket.cookies, None, touch=False)
            except HTTPException:
                return False
            return True

    try:
        exists, credentials = await run_in_threadpool(_check)
    except HTTPException as exc:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=str(exc.detail)[:120])
        return
    if not exists:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=f"no session {session_id}")
        return
    await websocket.accept()
    client = ctx.hub.subscribe(session_id, credentials)
    tasks = {asyncio.create_task(_send(websocket, client)), asyncio.create_task(_receive(websocket)),
             asyncio.create_task(_recheck(client, _still_valid))}
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        ctx.hub.unsubscribe(client)
        for task in tasks:
            task.cancel()
    if client.revoked is not None:
        with contextlib.suppress(Exception):  # the client may be gone already
            await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=client.revoked[:120])


async def _receive(websocket: WebSocket) -> None:
    """The client may send anything (pings); a disconnect ends the stream."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            await websocket.receive_text()


async def _recheck(client: LiveClient, still_valid) -> None:  # noqa: ANN001
    while client.revoked is None:
        await asyncio.sleep(RECHECK_S)
        if not await run_in_threadpool(still_valid):
            client.revoke(ENDED)
            return


async def _send(websocket: WebSocket, client: LiveClient) -> None:
    try:
        await websocket.send_text(f'{{"type": "hello", "session_id": {client.session_id}}}')
        while True:
            await websocket.send_text(await client.next_message())
    except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError, ClientRevoked):
        return
