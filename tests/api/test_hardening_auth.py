"""Accounts at the seams (docs/safety.md, "Accounts and input"): the log-in limits cannot be bypassed
(forwarded addresses, parallel guesses, many addresses), password hashing cannot take the server's
threads, live streams end with their credentials, a new password revokes tokens, names are unique
without regard to case, new passwords are long and not common, every response carries the security
headers, and /docs loads nothing from a CDN."""

from __future__ import annotations

import io
import queue
import re
import threading
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

from fesdash.api.auth import passwords
from fesdash.api.auth.core import forwarded_client
from fesdash.config import SettingsError, load_settings, parse_networks
from fesdash.store.models import ApiToken, AuditEvent, AuthSession
from fesdash.store.repositories import users as users_repo
from tests.conftest import REPO_ROOT
from tests.databases import BACKENDS

from .conftest import PASSWORD, audit_actions, make_api

WRONG = "not-the-password-at-all"


def _login(client: TestClient, name: str, password: str, **kw) -> httpx.Response:
    return client.post("/api/auth/login", json={"username": name, "password": password}, **kw)


def _parallel(n: int, fn) -> list:  # noqa: ANN001
    """``fn(i)`` in ``n`` threads released together; their results in order."""
    results: list = [None] * n
    barrier = threading.Barrier(n)

    def run(i: int) -> None:
        barrier.wait()
        results[i] = fn(i)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    return results


# -- the log-in limit ------------------------------------------------------------------------------------

def test_100_parallel_wrong_guesses_let_exactly_the_limit_through(api):
    api.make_user("ann")
    limit = api.ctx.settings.login_max_failures
    codes = _parallel(100, lambda i: _login(api.client, "ann", WRONG).status_code)
    assert codes.count(401) == limit and codes.count(429) == 100 - limit, sorted(codes)
    assert _login(api.client, "ann", PASSWORD).status_code == 429  # the right password waits too


def test_rotating_x_forwarded_for_still_gets_429_from_a_real_server(tmp_path):
    """``fesdash serve`` itself: uvicorn's proxy headers would believe X-Forwarded-For from 127.0.0.1."""
    from tests.e2e.conftest import run_server

    with run_server(tmp_path, (("ann", PASSWORD, "clinician"),)) as server, \
            httpx.Client(base_url=server.base_url, timeout=30) as c:
        codes = [_login(c, "ann", WRONG, headers={"X-Forwarded-For": f"198.51.100.{i}"}).status_code
                 for i in range(1, 8)]
        limit = load_settings().login_max_failures
        assert codes == [401] * limit + [429] * (7 - limit), codes
        r = _login(c, "ann", PASSWORD, headers={"X-Forwarded-For": "203.0.113.99"})
        assert r.status_code == 429 and "from this address" in r.json()["detail"]


@pytest.mark.parametrize("database", BACKENDS)
def test_forwarded_for_is_believed_only_from_trusted_proxies(tmp_path, monkeypatch, database):
    for api in make_api(tmp_path, monkeypatch, database=database, trusted_proxies="10.0.0.0/8"):
        api.make_user("ann")
        proxy = TestClient(api.app, client=("10.1.2.3", 40000))
        direct = TestClient(api.app, client=("192.0.2.1", 40000))
        limit = api.ctx.settings.login_max_failures
        # Behind the trusted proxy, each client's address counts on its own.
        for _ in range(limit):
            assert _login(proxy, "ann", WRONG, headers={"X-Forwarded-For": "203.0.113.7"}).status_code == 401
        assert _login(proxy, "ann", WRONG, headers={"X-Forwarded-For": "203.0.113.7"}).status_code == 429
        # A client's own X-Forwarded-For is kept by the proxy, which appends what it saw: the right-most
        # untrusted address is the client's, whatever it claims to the left.
        spoof = {"X-Forwarded-For": "203.0.113.8, 203.0.113.7"}
        assert _login(proxy, "ann", WRONG, headers=spoof).status_code == 429
        assert _login(proxy, "ann", WRONG, headers={"X-Forwarded-For": "203.0.113.8"}).status_code == 401
        # From an untrusted peer the header is ignored: rotating it changes nothing.
        codes = [_login(direct, "ann", WRONG, headers={"X-Forwarded-For": f"198.51.100.{i}"}).status_code
                 for i in range(limit + 2)]
        assert codes == [401] * limit + [429, 429]
        with api.ctx.session_factory() as db:
            ips = {row.ip for row in db.query(AuditEvent).filter(AuditEvent.action == "login_failed")}
        assert ips == {"203.0.113.7", "203.0.113.8", "192.0.2.1"}


def test_forwarded_chain_is_read_from_the_right_and_the_setting_is_checked():
    nets = parse_networks("10.0.0.0/8, 127.0.0.1")
    assert forwarded_client("10.0.0.1", ["1.2.3.4, 10.0.0.2"], nets) == "1.2.3.4"
    assert forwarded_client("10.0.0.1", ["6.6.6.6, 1.2.3.4"], nets) == "1.2.3.4"
    assert forwarded_client("10.0.0.1", ["6.6.6.6", "1.2.3.4"], nets) == "1.2.3.4"
    assert forwarded_client("10.0.0.1", ["garbage"], nets) == "10.0.0.1"
    assert forwarded_client("10.0.0.1", [], nets) == "10.0.0.1"
    assert forwarded_client("8.8.8.8", ["1.2.3.4"], nets) == "8.8.8.8"
    with pytest.raises(SettingsError, match="FESDASH_TRUSTED_PROXIES"):
        load_settings(trusted_proxies="10.0.0.0/8, proxy.local")
    from fesdash.tools.serve import uvicorn_options

    opts = uvicorn_options(load_settings(trusted_proxies="127.0.0.1"))
    assert opts["proxy_headers"] is False and opts["workers"] == 1


@pytest.mark.parametrize("database", BACKENDS)
def test_account_lock_spans_addresses_ends_after_its_window_and_an_admin_can_unlock_it(
        tmp_path, monkeypatch, database):
    for api in make_api(tmp_path, monkeypatch, database=database, trusted_proxies="10.0.0.1",
                        login_account_max_failures=8, login_account_window_s=600):
        now = [1000.0]
        api.ctx.limiter.clock = lambda now=now: now[0]
        uid = api.make_user("ann")
        api.make_user("boss", "admin")
        api.make_user("clin")
        proxy = TestClient(api.app, client=("10.0.0.1", 40000))

        def from_(address: str, password: str, proxy: TestClient = proxy) -> httpx.Response:
            return _login(proxy, "ann", password, headers={"X-Forwarded-For": address})

        for i in range(8):  # one or two guesses from each of many addresses: under the address limit
            assert from_(f"198.51.100.{i // 2}", WRONG).status_code == 401
        r = from_("203.0.113.50", PASSWORD)
        assert r.status_code == 429 and "account is locked" in r.json()["detail"]
        assert 0 < int(r.headers["retry-after"]) <= 600
        assert _login(api.client, "Ann", PASSWORD).status_code == 429  # the name in any case
        now[0] += 601  # the lock has an end
        assert from_("203.0.113.50", PASSWORD).status_code == 200

        for i in range(8):
            from_(f"198.51.100.{i}", WRONG)
        assert from_("203.0.113.51", PASSWORD).status_code == 429
        admin = api.login("boss")
        assert api.login("clin").post(f"/api/users/{uid}/unlock").status_code == 403
        assert admin.post("/api/users/99999/unlock").status_code == 404
        r = admin.post(f"/api/users/{uid}/unlock")
        assert r.status_code == 200 and r.json()["was_locked"] is True and "unlocked" in r.json()["detail"]
        assert from_("203.0.113.51", PASSWORD).status_code == 200
        assert "user_unlocked" in audit_actions(api)


def test_a_flood_of_logins_holds_no_worker_threads(api, monkeypatch):
    """240 log-ins at once: at most HASH_SLOTS password checks run together, the rest wait on the event
    loop, not on a worker thread, so the pool's threads stay free for everything else (measured from the
    pool's own count of threads in use), and are answered 503 with a sentence."""
    from anyio.to_thread import current_default_thread_limiter

    running, peak, lock = [0], [0], threading.Lock()

    def slow_verify(password_hash, password):  # noqa: ANN001  (an Argon2 check that takes 0.5 s)
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(0.5)
        with lock:
            running[0] -= 1
        return False

    monkeypatch.setattr("fesdash.api.routes.auth.verify_password", slow_verify)
    monkeypatch.setattr(passwords, "HASH_WAIT_S", 1.5)
    answers: list = []
    flood = threading.Thread(target=lambda: answers.extend(
        _parallel(240, lambda i: _login(api.client, f"user{i}", WRONG))))
    flood.start()
    threads_in_use = []

    def in_use() -> int:
        return current_default_thread_limiter().borrowed_tokens

    while flood.is_alive():  # the pool's count, read on the app's event loop
        threads_in_use.append(api.client.portal.call(in_use))
        time.sleep(0.05)
    flood.join()
    assert api.client.get("/api/auth/setup").status_code == 200
    assert 0 < peak[0] <= passwords.HASH_SLOTS
    assert max(threads_in_use) <= passwords.HASH_SLOTS + 2, max(threads_in_use)  # 40 without the bound
    codes = [a.status_code for a in answers]
    assert len(codes) == 240 and set(codes) <= {401, 503} and 401 in codes and 503 in codes
    busy = next(a for a in answers if a.status_code == 503)
    assert "busy" in busy.json()["detail"] and busy.headers["retry-after"]


# -- live streams end with their credentials ---------------------------------------------------------------

def _session(api, client) -> int:  # noqa: ANN001
    from fesdash.store.repositories import sessions as srepo

    pid = client.post("/api/participants", json={"code": "LIVE1"}).json()["id"]
    with api.ctx.session_factory() as db:
        s = srepo.create_session(db, pid, "virtual", None, None)
        db.commit()
        return s.id


class _Receiver:
    """Reads a test WebSocket on a thread of its own, so that a test can wait for a close with a bound
    (``receive`` itself blocks for ever)."""

    def __init__(self, ws) -> None:  # noqa: ANN001
        self.messages: queue.Queue = queue.Queue()
        threading.Thread(target=self._run, args=(ws,), daemon=True).start()

    def _run(self, ws) -> None:  # noqa: ANN001
        while True:
            try:
                msg = ws.receive()
            except Exception as exc:  # noqa: BLE001  the session raises once the server has closed
                self.messages.put({"type": "websocket.close", "code": getattr(exc, "code", None)})
                return
            self.messages.put(msg)
            if msg["type"] == "websocket.close":
                return

    def close_within(self, seconds: float = 5.0) -> dict | None:
        """The close message the server sends within ``seconds``, or None."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                msg = self.messages.get(timeout=left)
            except queue.Empty:
                return None
            if msg["type"] == "websocket.close":
                return msg
        return None


def _close_within(ws, seconds: float = 5.0) -> dict | None:  # noqa: ANN001
    return _Receiver(ws).close_within(seconds)


def test_live_stream_closes_when_its_user_logs_out(api, clinician):
    sid = _session(api, clinician)
    with clinician.websocket_connect(f"/api/sessions/{sid}/live") as ws:
        assert ws.receive_json()["type"] == "hello"
        assert clinician.post("/api/auth/logout").status_code == 204
        closed = _close_within(ws)
    assert closed is not None and closed["code"] == 1008


def test_live_stream_closes_when_its_token_is_revoked_or_the_password_is_reset(api, admin, clinician):
    sid = _session(api, clinician)
    created = clinician.post("/api/auth/tokens", json={"name": "viewer"}).json()
    bearer = TestClient(api.app, headers={"Authorization": f"Bearer {created['token']}"})
    with bearer.websocket_connect(f"/api/sessions/{sid}/live") as ws:
        assert ws.receive_json()["type"] == "hello"
        assert clinician.delete(f"/api/auth/tokens/{created['id']}").status_code == 204
        assert (_close_within(ws) or {}).get("code") == 1008

    uid = clinician.get("/api/auth/me").json()["id"]
    with clinician.websocket_connect(f"/api/sessions/{sid}/live") as ws:
        assert ws.receive_json()["type"] == "hello"
        r = admin.patch(f"/api/users/{uid}", json={"password": "a-brand-new-passphrase"})
        assert r.status_code == 200
        assert (_close_within(ws) or {}).get("code") == 1008


def test_live_stream_closes_when_its_log_in_ends_elsewhere(api, clinician, monkeypatch):
    """A log-in removed behind the server's back (a timeout, another process) ends the stream at the next
    periodic re-check."""
    monkeypatch.setattr("fesdash.api.routes.live.RECHECK_S", 0.2)
    sid = _session(api, clinician)
    with clinician.websocket_connect(f"/api/sessions/{sid}/live") as ws:
        assert ws.receive_json()["type"] == "hello"
        receiver = _Receiver(ws)
        assert receiver.close_within(0.6) is None  # still valid: the re-checks let it run
        with api.ctx.session_factory() as db:
            db.query(AuthSession).delete()
            db.commit()
        closed = receiver.close_within(5.0)
    assert closed is not None and closed["code"] == 1008


# -- tokens, names, passwords ----------------------------------------------------------------------------

def test_a_new_password_revokes_the_users_api_tokens(api, admin, clinician):
    token = clinician.post("/api/auth/tokens", json={"name": "script"}).json()["token"]
    other = api.bearer("admin")  # someone else's token is untouched
    bearer = TestClient(api.app, headers={"Authorization": f"Bearer {token}"})
    assert bearer.get("/api/auth/me").status_code == 200
    uid = clinician.get("/api/auth/me").json()["id"]
    assert admin.patch(f"/api/users/{uid}", json={"role": "admin"}).status_code == 200
    assert bearer.get("/api/auth/me").status_code == 200  # only a new password revokes
    assert admin.patch(f"/api/users/{uid}", json={"password": "a-brand-new-passphrase"}).status_code == 200
    r = bearer.get("/api/auth/me")
    assert r.status_code == 401 and "revoked" in r.json()["detail"]
    assert other.get("/api/auth/me").status_code == 200
    with api.ctx.session_factory() as db:
        assert all(t.revoked_at is not None for t in db.query(ApiToken).filter(ApiToken.user_id == uid))
        event = db.query(AuditEvent).filter(AuditEvent.action == "user_changed").order_by(
            AuditEvent.id.desc()).first()
        assert event.details["password"] == "changed" and len(event.details["tokens_revoked"]) == 1


def test_user_names_are_unique_without_regard_to_case(api, admin):
    r = admin.post("/api/users", json={"username": "Nurse", "password": PASSWORD, "role": "clinician"})
    assert r.status_code == 201
    r = admin.post("/api/users", json={"username": "nurse", "password": PASSWORD, "role": "clinician"})
    assert r.status_code == 409 and "username" in r.json()["detail"] and "case" in r.json()["detail"]
    with api.ctx.session_factory() as db, pytest.raises(users_repo.DuplicateError):
        users_repo.create_user(db, "NURSE", "h", "clinician")
    # The database refuses it too (the unique index on lower(username), migration 0002).
    with api.ctx.session_factory() as db, pytest.raises(IntegrityError):
        db.execute(text("INSERT INTO users (username, password_hash, role, is_active, created_at) "
                        "VALUES ('nURSE', 'h', 'clinician', true, CURRENT_TIMESTAMP)"))
        db.commit()
    assert api.login("NURSE").get("/api/auth/me").json()["username"] == "Nurse"


@pytest.mark.parametrize(("password", "reason"), [
    ("eleven-char", "at least 12 characters"),
    ("Password2024!", "most common"),
    ("p@ssw0rd12345", "most common"),
    ("123456789012", "most common"),
    ("qwertyqwerty", "most common"),
    ("correct-horse-battery", "most common"),
    ("aaaaaaaaaaaaaaaa", "repeated"),
])
def test_new_passwords_are_long_and_not_common(api, admin, password, reason):
    r = admin.post("/api/users", json={"username": "nurse", "password": password, "role": "clinician"})
    assert r.status_code == 422
    (error,) = r.json()["detail"]
    assert error["loc"][-1] == "password" and reason in error["msg"] and password not in r.text
    uid = admin.get("/api/auth/me").json()["id"]
    r = admin.patch(f"/api/users/{uid}", json={"password": password})
    assert r.status_code == 422 and "password" in r.text and password not in r.text


def test_password_built_on_the_user_name_is_refused_and_a_passphrase_is_accepted(api, admin):
    r = admin.post("/api/users", json={"username": "margaret", "password": "Margaret2024!!",
                                       "role": "clinician"})
    assert r.status_code == 422 and "user name" in r.json()["detail"][0]["msg"]
    r = admin.post("/api/users", json={"username": "margaret", "password": "tulips-by-the-river",
                                       "role": "clinician"})
    assert r.status_code == 201


def test_setup_and_the_cli_apply_the_password_rules(api, monkeypatch, capsys):
    token = re.search(r"token=([A-Za-z0-9_-]+)", api.printed[0]).group(1)
    r = api.client.post("/api/auth/setup", json={"token": token, "username": "chief",
                                                 "password": "Welcome12345"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "password"
    from fesdash.cli import main

    monkeypatch.setattr("sys.stdin", io.StringIO("Password2024!\n"))
    assert main(["user", "create", "ann", "--role", "admin", "--password-stdin"]) == 2
    assert "password: is one of the most common" in capsys.readouterr().err
    monkeypatch.setattr("sys.stdin", io.StringIO("tulips-by-the-river\n"))
    assert main(["user", "create", "bad name!", "--role", "admin", "--password-stdin"]) == 2
    assert "NAME" in capsys.readouterr().err


# -- security headers and /docs --------------------------------------------------------------------------

@pytest.mark.parametrize("path", ["/", "/index.html", "/js/app.js", "/css/app.css", "/api/health",
                                  "/api/nope", "/api/auth/me", "/static/plotly.min.js", "/no-such-file"])
def test_every_response_carries_the_security_headers(api, path):
    r = api.client.get(path)
    csp = r.headers.get("content-security-policy", "")
    directives = {d.split()[0]: d.split()[1:] for d in csp.split("; ") if d}
    assert directives["script-src"] == ["'self'"]  # no inline script, no eval, no CDN
    assert directives["frame-ancestors"] == ["'none'"] and directives["object-src"] == ["'none'"]
    assert directives["connect-src"] == ["'self'"]
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "no-referrer" and r.headers["x-frame-options"] == "DENY"


def test_the_trial_report_gets_a_sandboxed_policy_of_its_own(api, clinician):
    r = clinician.get("/api/trials/1/report")
    csp = r.headers["content-security-policy"]
    assert "sandbox allow-scripts" in csp and "connect-src 'none'" in csp and "frame-ancestors 'none'" in csp
    assert r.headers["x-content-type-options"] == "nosniff"


def test_the_frontend_has_no_inline_script_handler_or_style():
    frontend = REPO_ROOT / "frontend"
    html = (frontend / "index.html").read_text()
    assert not re.search(r"<script(?![^>]*\ssrc=)[^>]*>", html), "inline <script>"
    assert not re.search(r"\son[a-z]+\s*=", html), "inline event handler"
    assert not re.search(r"\sstyle\s*=|<style", html), "inline style"
    for js in Path(frontend / "js").rglob("*.js"):
        source = js.read_text()
        for pattern in (r"\beval\s*\(", r"new\s+Function\s*\(", r"\.innerHTML\s*=",
                        r"setAttribute\(\s*[\"']on", r"javascript:"):
            assert not re.search(pattern, source), (js.name, pattern)


def test_docs_load_nothing_from_a_cdn(api):
    for path in ("/docs", "/redoc", "/docs/oauth2-redirect"):
        r = api.client.get(path)
        assert r.status_code == 404 and "cdn" not in r.text.lower(), path
    assert api.client.get("/api/openapi.json").status_code == 200
