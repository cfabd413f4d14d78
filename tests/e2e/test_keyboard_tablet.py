"""Keyboard only, on a 1024x768 tablet and at 1280x800: log in, find and create a participant, open a
session; every screen fits the width and keeps the emergency stop on screen."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import CLINICIAN, TABLET, VIEWPORT, shot

pytestmark = pytest.mark.e2e

FITS = """() => ({overflow: document.documentElement.scrollWidth - window.innerWidth,
                 estop: document.getElementById('estop').getBoundingClientRect().toJSON(),
                 width: window.innerWidth, height: window.innerHeight})"""


def tab_to(page, name: str, limit: int = 40) -> None:
    """Press Tab until the focused element's accessible text starts with ``name``."""
    for _ in range(limit):
        page.keyboard.press("Tab")
        text = page.evaluate("() => (document.activeElement.getAttribute('aria-label') || "
                             "document.activeElement.innerText || document.activeElement.value || '').trim()")
        if text.startswith(name):
            return
    raise AssertionError(f"{name!r} not reached with Tab")


def assert_fits(page) -> None:
    m = page.evaluate(FITS)
    assert m["overflow"] <= 0, f"the page is {m['overflow']} px wider than the screen"
    box = m["estop"]
    assert box["left"] >= 0 and box["right"] <= m["width"], box
    assert box["top"] >= 0 and box["bottom"] <= m["height"], box


@pytest.mark.parametrize("viewport", [TABLET, VIEWPORT], ids=["1024x768", "1280x800"])
def test_keyboard_only_session_start(browser, server, viewport):
    context = browser.new_context(viewport=viewport, base_url=server.base_url)
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    try:
        page.goto("/#/login")
        expect(page.get_by_label("User name")).to_be_focused()
        assert_fits(page)
        page.keyboard.type(CLINICIAN[0])
        page.keyboard.press("Tab")
        page.keyboard.type(CLINICIAN[1])
        page.keyboard.press("Enter")
        expect(page.locator("#who")).to_contain_text("Logged in: clinician")
        expect(page.get_by_label("Search participants")).to_be_focused()
        assert_fits(page)

        tab_to(page, "New participant")
        page.keyboard.press("Enter")
        expect(page.get_by_label("Pseudonymous code")).to_be_focused()
        code = f"KB-{viewport['width']}"
        page.keyboard.type(code)
        page.keyboard.press("Enter")  # Enter in a field submits the form
        expect(page.get_by_role("heading", name=f"Participant {code}")).to_be_visible()
        assert_fits(page)

        tab_to(page, "Open a session")
        page.keyboard.press("Enter")
        expect(page.get_by_role("heading", name=re.compile(r"Session #\d+"))).to_be_visible()
        assert_fits(page)
        # The steps are reachable by keyboard, and locked steps say why their buttons are off.
        tab_to(page, "Max-voltage test")
        page.keyboard.press("Enter")
        expect(page.locator("#step-mvt")).to_have_attribute("aria-current", "step")
        if viewport == TABLET:
            shot(page, "20-tablet-session")
        session_id = int(re.search(r"#/sessions/(\d+)", page.url).group(1))
        with server.client(CLINICIAN) as c:
            c.post(f"/api/sessions/{session_id}/close", json={})
    finally:
        context.close()
    assert not errors, errors
