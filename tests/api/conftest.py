"""Fixtures for the API tests: an app on a fresh migrated database (SQLite, and PostgreSQL for ``api``),
clients logged in by cookie (with the CSRF header) or by bearer token."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from fesdash.api.app import create_app
from fesdash.api.auth.passwords import hash_password
from fesdash.config import load_settings
from fesdash.store import migrate
from fesdash.store.repositories import users as users_repo
from tests.databases import BACKENDS, fresh_database

PASSWORD = "violet-harbour-lantern"


class Api:
    """The app, its context, the printed setup link, and helpers to make users and clients."""

    def __init__(self, app, client: TestClient, printed: list[str]) -> None:
        self.app = app
        self.ctx = app.state.context
        self.client = client
        self.printed = printed

    def make_user(self, username: str, role: str = "clinician", password: str = PASSWORD) -> int:
        with self.ctx.session_factory() as db:
            user = users_repo.create_user(db, username, hash_password(password), role)
            db.commit()
            return user.id

    def login(self, username: str, password: str = PASSWORD) -> TestClient:
        """A new client with its own cookie jar, logged in, sending the CSRF header."""
        c = TestClient(self.app)
        r = c.post("/api/auth/login", json={"username": username, "password": password})
        assert r.status_code == 200, r.text
        c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
        return c

    def bearer(self, username: str) -> TestClient:
        c = self.login(username)
        token = c.post("/api/auth/tokens", json={"name": "script"}).json()["token"]
        b = TestClient(self.app)
        b.headers["Authorization"] = f"Bearer {token}"
        return b


def make_api(tmp_path, monkeypatch, station_factory=None, database: str = "sqlite",
             **settings) -> Iterator[Api]:
    with fresh_database(database, tmp_path) as url:
        migrate.upgrade(url)
        s = load_settings(database_url=url, virtual_speed=0, **settings)
        app = create_app(s, station_factory=station_factory, start_station=station_factory is not None)
        printed: list[str] = []
        app.state.context._print_setup_link = printed.append
        with TestClient(app) as client:
            yield Api(app, client, printed)


@pytest.fixture(params=BACKENDS)
def api(request, tmp_path, monkeypatch) -> Iterator[Api]:
    """An app without a station (auth, users, participants, trials from the store), on a SQLite file and
    on PostgreSQL (tests/databases.py)."""
    yield from make_api(tmp_path, monkeypatch, database=request.param)


@pytest.fixture()
def admin(api) -> TestClient:
    api.make_user("admin", "admin")
    return api.login("admin")


@pytest.fixture()
def clinician(api) -> TestClient:
    api.make_user("clin", "clinician")
    return api.login("clin")


def thread_station(settings, sinks):
    """The runtime's real control loop, in a thread of the test process, on virtual time (speed 0)."""
    from fesdash.api.app import control_config
    from fesdash.runtime.station import StationClient

    return StationClient(control_config(settings), sinks=sinks, in_thread=True).start()


@pytest.fixture()
def station_api(tmp_path, monkeypatch) -> Iterator[Api]:
    """An app with the station's control loop running in a thread at speed 0."""
    yield from make_api(tmp_path, monkeypatch, station_factory=thread_station)


def wait_trial(client: TestClient, trial_id: int, timeout_s: float = 60.0) -> dict:
    """Poll ``GET /api/trials/{id}`` until the trial has left ``running`` (bounded)."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        trial = client.get(f"/api/trials/{trial_id}").json()
        if trial["status"] != "running" or time.monotonic() > deadline:
            return trial
        time.sleep(0.05)  # waits for the loop thread and the worker pool, not for simulated time


def audit_actions(api: Api) -> list[str]:
    from fesdash.store.models import AuditEvent

    with api.ctx.session_factory() as db:
        return [row.action for row in db.query(AuditEvent).order_by(AuditEvent.id)]
