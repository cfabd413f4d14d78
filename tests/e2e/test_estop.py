"""The emergency stop in the browser: one key (Escape) during a tracking trial puts the stimulation at zero
and the station in E-STOP within a second, and the trial is aborted with its samples kept. It works
without a log-in too (DESIGN.md section 3)."""

from __future__ import annotations

import re
import time

import pytest
from playwright.sync_api import expect

from tests.e2e import flows
from tests.e2e.conftest import ADMIN, login, shot
from tests.e2e.samples import records

pytestmark = pytest.mark.e2e


def _start_long_trial(page, duration_s: float = 600) -> None:
    """The longest trial (600 s of virtual time, a few seconds of wall time at speed 0); its preview
    covers the first 120 s."""
    page.locator("#step-tuning").click()
    page.get_by_role("button", name="step 10 N", exact=True).click()
    page.get_by_label("Duration (s)").fill(f"{duration_s:g}")
    page.get_by_role("button", name="Preview on the model").click()
    expect(page.get_by_text("Preview done.")).to_be_visible(timeout=60_000)
    page.locator("#step-tracking").click()
    page.get_by_role("button", name="Start trial on the participant").click()


def test_escape_key_stops_a_trial_within_one_second(page, server):
    pid, sid = flows.prepare_session_via_api(server, "E2E-ESTOP")
    login(page, ADMIN)
    page.goto(f"/#/sessions/{sid}")
    estop = page.get_by_role("button", name=re.compile("Emergency stop"))
    expect(estop).to_contain_text("Esc")
    _start_long_trial(page)
    state = page.locator("#station-state")
    expect(state).to_have_attribute("data-state", "stimulating", timeout=20_000)
    expect(state).to_contain_text("STIMULATING")
    with server.client() as c:
        running = [t for t in c.get(f"/api/trials?session_id={sid}&kind=tracking").json()["items"]
                   if t["status"] == "running"]
        assert len(running) == 1
        trial_id = running[0]["id"]
        # Wait until the muscle is being driven, so that zero is a change.
        deadline = time.monotonic() + 20
        while flows.station(c)["intensity"] <= 0:
            assert time.monotonic() < deadline
            time.sleep(0.02)

        # Time, in the page, from the key to the state bar showing E-STOP.
        page.evaluate("""() => {
          window.__estopTimes = {};
          window.addEventListener('keydown', () => { window.__estopTimes.key = performance.now(); },
                                  {capture: true, once: true});
          const el = document.getElementById('station-state');
          new MutationObserver(() => {
            if (el.dataset.state === 'estop' && !window.__estopTimes.shown) {
              window.__estopTimes.shown = performance.now();
            }
          }).observe(el, {attributes: true});
        }""")
        pressed = time.monotonic()
        page.keyboard.press("Escape")
        expect(state).to_have_attribute("data-state", "estop", timeout=1000)
        expect(state).to_contain_text("E-STOP latched")
        while flows.station(c)["intensity"] != 0.0:
            assert time.monotonic() - pressed < 1.0, "stimulation not at zero within 1 s of the key"
            time.sleep(0.01)
        zero_s = time.monotonic() - pressed
        assert zero_s < 1.0
        times = page.evaluate("window.__estopTimes")
        assert 0 <= times["shown"] - times["key"] < 1000, times
        print(f"e-stop key: E-STOP on screen after {times['shown'] - times['key']:.0f} ms, "
              f"stimulation at zero (GET /api/runtime) within {zero_s * 1000:.0f} ms")
        shot(page, "14-estop-latched")

        trial = flows.wait_trial(server, trial_id, timeout_s=20)
        assert trial["status"] == "aborted"
        assert trial["sample_count"] > 0
        kinds = [e["kind"] for e in c.get(f"/api/trials/{trial_id}").json()["events"]]
        assert "estop" in kinds
        samples = records(c.get(f"/api/trials/{trial_id}/samples?format=json").json())
        assert len(samples) == trial["sample_count"]
        # The trial was stimulating when it was stopped; its samples are kept up to the e-stop.
        assert max(s["stimulation"] for s in samples) > 0
        estop_t = next(e["t_s"] for e in c.get(f"/api/trials/{trial_id}").json()["events"]
                       if e["kind"] == "estop")
        assert samples[-1]["t_s"] <= estop_t + 0.011

        # Nothing may start while the e-stop is latched; the screen says so and the buttons are off.
        page.locator("#step-tracking").click()
        expect(page.get_by_role("button", name="Start trial on the participant")).to_be_disabled()
        expect(page.locator("#panel-tracking")).to_contain_text("E-stop is latched")

        # Releasing needs a logged-in clinician, from the top bar.
        page.once("dialog", lambda d: d.accept())
        page.get_by_role("button", name=re.compile("Release E-stop")).click()
        expect(state).to_have_attribute("data-state", "idle", timeout=5000)
    flows.close_session(server, sid)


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
