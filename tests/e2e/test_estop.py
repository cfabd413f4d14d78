"""The emergency stop works without a log-in (DESIGN.md section 3): after the log-in has expired, the key
still stops the station, and logging in again returns to where the user was. (The e-stop during a trial
is in test_trials_live_and_estop.py.)"""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import ADMIN, login, shot

pytestmark = pytest.mark.e2e


def test_estop_works_after_the_login_expired(page, server):
    login(page, ADMIN)
    page.goto("/#/participants")
    # The log-in ends (as after the idle timeout): the next request gets 401 and the page goes to log-in.
    page.context.clear_cookies()
    page.get_by_role("button", name="New participant").click()
    page.get_by_label("Pseudonymous code").fill("E2E-EXPIRED")
    page.get_by_role("button", name="Create participant").click()
    expect(page.get_by_role("heading", name="Log in")).to_be_visible()
    expect(page.locator("#banner")).to_contain_text("log-in has expired")
    expect(page).to_have_url(re.compile(r"#/login\?next="))
    shot(page, "15-login-expired")

    # The focus is in the log-in form's user-name field: the key works from a text field too.
    expect(page.get_by_label("User name")).to_be_focused()
    page.keyboard.press("Escape")
    expect(page.locator("#station-state")).to_have_attribute("data-state", "estop", timeout=1000)
    with server.client() as c:
        assert c.get("/api/runtime").json()["state"] == "estop"
        c.post("/api/estop/release", json={}).raise_for_status()
    # Logging in again goes back to where the user was.
    page.get_by_label("User name").fill(ADMIN[0])
    page.get_by_label("Password").fill(ADMIN[1])
    page.get_by_role("button", name="Log in").click()
    expect(page.get_by_role("heading", name="Participants")).to_be_visible()
