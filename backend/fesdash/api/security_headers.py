"""Security headers on every HTTP response, as a pure ASGI middleware (it never buffers or re-reads a body,
so streamed answers and the e-stop's path stay as fast as without it; WebSockets pass untouched).

- ``Content-Security-Policy``: the dashboard loads scripts only from this server (no inline script, no
  ``eval``, no CDN), connects only to this server (REST and its WebSocket), and may not be framed
  (``frame-ancestors 'none'``, with ``X-Frame-Options: DENY`` for older browsers). Inline *styles* stay
  allowed: plotly.js sets style attributes on the plots it draws and inserts its own stylesheet; an
  injected style can change how a page looks but cannot run code, and the dashboard builds its DOM
  without ``innerHTML`` (frontend/js/dom.js).
- The trial report (``/api/trials/{id}/report``) is a self-contained page for saving and printing: its
  plotly.js and figures are inline scripts by design. It gets a policy of its own: inline scripts, but in
  a sandbox (an opaque origin: no cookies, no same-origin requests) that may connect nowhere.
- ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: no-referrer`` (links out never carry a URL
  such as the one-time setup link), ``Cross-Origin-Opener-Policy: same-origin``, and a
  ``Permissions-Policy`` that turns off what the dashboard never uses.

A header the application has already set is kept (a route may set a stricter policy of its own).
"""

from __future__ import annotations

import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

DASHBOARD_CSP = "; ".join((
    "default-src 'self'",
    "script-src 'self'",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "font-src 'self'",
    "connect-src 'self'",
    "object-src 'none'",
    "base-uri 'none'",
    "form-action 'self'",
    "frame-ancestors 'none'",
))
REPORT_CSP = "; ".join((
    "default-src 'none'",
    "script-src 'unsafe-inline'",
    "style-src 'unsafe-inline'",
    "img-src data: blob:",
    "font-src data:",
    "connect-src 'none'",
    "base-uri 'none'",
    "form-action 'none'",
    "frame-ancestors 'none'",
    "sandbox allow-scripts allow-downloads",
))
#: Pages whose inline scripts are theirs by design (see the module's docstring).
REPORT_PATH = re.compile(r"^/api/trials/[^/]+/report/?$")

COMMON_HEADERS: tuple[tuple[bytes, bytes], ...] = (
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=(), payment=(), usb=(), serial=()"),
)


def policy_for(path: str) -> str:
    return REPORT_CSP if REPORT_PATH.match(path) else DASHBOARD_CSP


class SecurityHeadersMiddleware:
    """Adds the headers above to every ``http`` response start message."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = (*COMMON_HEADERS, (b"content-security-policy", policy_for(scope.get("path", "")).encode()))

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                headers.extend((name, value) for name, value in extra if name not in present)
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)
