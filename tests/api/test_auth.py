from __future__ import annotations

import re
from datetime import timedelta

from fastapi.testclient import TestClient

from fesdash.api.auth.tokens import digest
from fesdash.store.models import ApiToken, AuthSession

from .conftest import PASSWORD


def test_first_start_prints_a_one_time_setup_link_that_creates_the_admin(api):
    assert api.client.get("/api/auth/setup").json() == {"needed": True}
    assert len(api.printed) == 1
    token = re.search(r"#/setup\?token=([A-Za-z0-9_-]+)", api.printed[0]).group(1)
    body = {"username": "first", "password": "long-password-1"}
    r = api.client.post("/api/auth/setup", json={**body, "token": "wrong"})
    assert r.status_code == 403 and "token" in r.json()["detail"]
    r = api.client.post("/api/auth/setup", json={**body, "token": token})
    assert r.status_code == 201 and r.json()["user"]["role"] == "admin" and r.json()["csrf_token"]
    assert api.client.get("/api/auth/me").json()["username"] == "first"  # logged in by the setup
    assert api.client.get("/api/auth/setup").json() == {"needed": False}
    r = api.client.post("/api/auth/setup", json={**body, "token": token, "username": "second"})
    assert r.status_code == 409


def test_no_setup_link_when_a_user_exists(tmp_path, monkeypatch):
    from fesdash.store import migrate
    from fesdash.store.engine import make_engine, make_session_factory
    from fesdash.store.repositories import users

    from .conftest import make_api

    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"      # the file make_api's SQLite database lives in
    migrate.upgrade(url)
    engine = make_engine(url)
    with make_session_factory(engine)() as db:
        users.create_user(db, "x", "h", "admin")
        db.commit()
    engine.dispose()
    for api in make_api(tmp_path, monkeypatch):
        assert api.printed == [] and api.client.get("/api/auth/setup").json() == {"needed": False}


def test_login_cookie_is_httponly_strict_and_logout_invalidates_it(api):
    api.make_user("ann")
    c = TestClient(api.app)
    r = c.post("/api/auth/login", json={"username": "ann", "password": PASSWORD})
    assert r.status_code == 200
    assert set(r.json()) == {"user", "csrf_token"} and r.json()["user"]["username"] == "ann"
    cookie = next(h for h in r.headers.get_list("set-cookie") if h.startswith("fesdash_session="))
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
    secret = cookie.split(";")[0].split("=", 1)[1]
    with api.ctx.session_factory() as db:  # only the hash is stored
        assert db.get(AuthSession, digest(secret)) is not None and db.get(AuthSession, secret) is None
    assert c.get("/api/auth/me").status_code == 200
    csrf = r.json()["csrf_token"]
    assert c.post("/api/auth/logout").status_code == 403  # no CSRF header
    assert c.post("/api/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
    stolen = TestClient(api.app)
    stolen.cookies.set("fesdash_session", secret)
    assert stolen.get("/api/auth/me").status_code == 401


def test_wrong_password_and_unknown_user_are_the_same_401(api):
    api.make_user("ann")
    a = api.client.post("/api/auth/login", json={"username": "ann", "password": "nope-nope"})
    b = api.client.post("/api/auth/login", json={"username": "nobody", "password": "nope-nope"})
    assert a.status_code == b.status_code == 401 and a.json() == b.json()


def test_failed_logins_are_rate_limited(api):
    api.make_user("ann")
    for _ in range(api.ctx.settings.login_max_failures):
        assert api.client.post("/api/auth/login", json={"username": "ann",
                                                        "password": "x"}).status_code == 401
    r = api.client.post("/api/auth/login", json={"username": "ann", "password": PASSWORD})
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0 and "try again" in r.json()["detail"]
    other = api.client.post("/api/auth/login", json={"username": "ann2", "password": "x"})
    assert other.status_code == 401  # other names are not locked out


def test_idle_and_absolute_timeouts_end_the_session(api):
    api.make_user("ann")
    c = api.login("ann")
    with api.ctx.session_factory() as db:
        row = db.query(AuthSession).one()
        row.last_seen_at -= timedelta(seconds=api.ctx.settings.session_idle_timeout_s + 1)
        db.commit()
    r = c.get("/api/auth/me")
    assert r.status_code == 401 and "timed out" in r.json()["detail"]
    c = api.login("ann")
    with api.ctx.session_factory() as db:
        row = db.query(AuthSession).one()
        row.created_at -= timedelta(seconds=api.ctx.settings.session_absolute_timeout_s + 1)
        db.commit()
    assert c.get("/api/auth/me").status_code == 401


def test_csrf_header_required_for_cookie_writes_not_for_bearer(api, clinician):
    no_csrf = TestClient(api.app)
    no_csrf.cookies = clinician.cookies
    r = no_csrf.post("/api/participants", json={"code": "P1"})
    assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]
    assert clinician.post("/api/participants", json={"code": "P1"}).status_code == 201
    bearer = api.bearer("clin")
    assert bearer.post("/api/participants", json={"code": "P2"}).status_code == 201


def test_tokens_are_shown_once_stored_hashed_listed_and_revocable(api, clinician):
    r = clinician.post("/api/auth/tokens", json={"name": "automation"})
    assert r.status_code == 201
    token, token_id = r.json()["token"], r.json()["id"]
    with api.ctx.session_factory() as db:
        row = db.get(ApiToken, token_id)
        assert row.token_hash == digest(token) and token not in (row.token_hash, row.prefix)
    listed = clinician.get("/api/auth/tokens").json()
    assert [t["id"] for t in listed] == [token_id] and "token" not in listed[0]
    b = TestClient(api.app, headers={"Authorization": f"Bearer {token}"})
    assert b.get("/api/auth/me").json()["username"] == "clin"
    assert clinician.delete(f"/api/auth/tokens/{token_id}").status_code == 204
    assert b.get("/api/auth/me").status_code == 401
    assert clinician.delete("/api/auth/tokens/999").status_code == 404
    bad = TestClient(api.app, headers={"Authorization": "Basic abc"})
    assert bad.get("/api/auth/me").status_code == 401


def test_others_tokens_cannot_be_revoked_by_a_clinician(api, clinician):
    api.make_user("other")
    other = api.login("other")
    tid = other.post("/api/auth/tokens", json={"name": "x"}).json()["id"]
    assert clinician.delete(f"/api/auth/tokens/{tid}").status_code == 404


def test_login_validation_names_the_field(api):
    r = api.client.post("/api/auth/login", json={"username": "ann"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "password"
