"""First-run setup from the one-time link the server prints, and the admin screens: users and roles,
API tokens, the audit log."""

from __future__ import annotations

import re
import time

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import ADMIN, login, run_server, shot

pytestmark = pytest.mark.e2e


def _setup_link(log, timeout_s: float = 20) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = re.search(r"http://\S+/#/setup\?token=\S+", log.read_text())
        if m:
            return m.group(0)
        time.sleep(0.1)
    raise AssertionError(f"no setup link in the server's output:\n{log.read_text()[-2000:]}")


def test_first_run_setup_creates_the_admin(browser, server, tmp_path):
    with run_server(tmp_path, users=()) as fresh:
        link = _setup_link(fresh.log)
        context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=fresh.base_url)
        page = context.new_page()
        try:
            # Without users, the log-in page sends the visitor to the setup page.
            page.goto("/#/login")
            expect(page.get_by_role("heading", name="First-run setup")).to_be_visible()
            page.goto(link.replace(link.split("/#/")[0], fresh.base_url))
            expect(page.get_by_label("Setup token")).to_be_hidden()  # it came with the link
            page.get_by_label("User name").fill("chief")
            page.get_by_label("Password", exact=True).fill("a-long-password")
            page.get_by_label("Repeat the password").fill("a-long-password")
            shot(page, "00-first-run-setup")
            page.get_by_role("button", name="Create administrator").click()
            expect(page.locator("#who")).to_have_text("Logged in: chief (admin)")
            # Setup is once only.
            body = {"token": link.split("token=")[1], "username": "x", "password": "another-pass"}
            r = httpx.post(f"{fresh.base_url}/api/auth/setup", json=body)
            assert r.status_code == 409
        finally:
            context.close()


def test_admin_manages_users_tokens_and_sees_the_audit_log(page, server):
    login(page, ADMIN)
    page.get_by_role("link", name="Users").click()
    page.get_by_label("User name").fill("nurse1")
    page.get_by_label("Password").fill("nurse-password")
    page.get_by_label("Role", exact=True).select_option("clinician")
    page.get_by_role("button", name="Create user").click()
    row = page.locator("#user-list tr", has_text="nurse1")
    expect(row).to_be_visible()
    row.get_by_label("Role of nurse1").select_option("admin")
    expect(page.get_by_text("nurse1: role admin.")).to_be_visible()
    page.locator("#user-list tr", has_text="nurse1").get_by_role("button", name="Deactivate").click()
    expect(page.get_by_text("nurse1: deactivated.")).to_be_visible()
    shot(page, "17-admin-users")
    with httpx.Client(base_url=server.base_url) as c:
        assert c.post("/api/auth/login", json={"username": "nurse1", "password": "nurse-password"}
                      ).status_code == 401

    page.get_by_role("link", name="API tokens").click()
    # wait for the tokens screen: until it replaces the users screen, a loose "Name" also matches the
    # users screen's "User name", and the token form is then submitted empty (CI saw that race once)
    expect(page.get_by_role("heading", name="API tokens", exact=True)).to_be_visible()
    page.get_by_label("Name", exact=True).fill("analysis script")
    page.get_by_role("button", name="Create token").click()
    token = page.locator("#new-token code").inner_text().strip()
    assert len(token) > 20
    with httpx.Client(base_url=server.base_url, headers={"Authorization": f"Bearer {token}"}) as c:
        assert c.get("/api/auth/me").json()["username"] == ADMIN[0]
        shot(page, "18-api-tokens")
        row = page.locator("#token-list tr", has_text="analysis script")
        row.get_by_role("button", name="Revoke").click()
        expect(row).to_contain_text("revoked")
        assert c.get("/api/auth/me").status_code == 401

    page.get_by_role("link", name="Audit log").click()
    expect(page.locator("#audit-list")).to_contain_text("token_revoked")
    expect(page.locator("#audit-list")).to_contain_text("user_created")
    shot(page, "19-audit-log")
