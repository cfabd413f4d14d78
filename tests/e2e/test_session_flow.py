"""A whole clinical session in the browser, on the virtual paper participant (issue 7, "Done when"):
log in; create a participant; the max-voltage test with the stop button; identification; the tuning
preview; a step and a sine trial; review the trial; download its CSV; log out. Screenshots of the screens
go to docs/screenshots/ for docs/user-guide.md."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

from tests.e2e import flows
from tests.e2e.conftest import CLINICIAN, login, shot

pytestmark = pytest.mark.e2e


def test_whole_session_on_the_virtual_participant(page, server, tmp_path):
    page.goto("/#/login")
    expect(page.get_by_role("button", name=re.compile("Emergency stop"))).to_be_visible()
    shot(page, "01-login")
    login(page, CLINICIAN)
    expect(page.locator("#who")).to_have_text("Logged in: clinician (clinician)")

    pid = flows.create_participant(page, "E2E-FLOW", screenshots=True)
    page.goto("/#/participants")
    page.get_by_label("Search participants").fill("E2E-FL")
    expect(page.locator("#participant-list").get_by_role("link", name="E2E-FLOW")).to_be_visible()
    shot(page, "03-participants")
    page.locator("#participant-list").get_by_role("link", name="E2E-FLOW").click()

    sid = flows.open_session(page)
    expect(page.locator("#devices-kind")).to_have_text("SIMULATED devices")
    shot(page, "04-session-checklist")
    flows.confirm_checklist(page)
    flows.tare(page)
    shot(page, "05-session-devices")

    # The steps after the max-voltage test are locked until it is done.
    expect(page.locator("#step-identification")).to_have_attribute("data-status", "locked")
    tolerated = flows.max_voltage_test(page, server, stop_at=86, screenshots=True)
    with server.client() as c:
        session = c.get(f"/api/sessions/{sid}").json()
        mvt = c.get(f"/api/trials?session_id={sid}&kind=max_voltage_test").json()["items"][0]
        mvt = c.get(f"/api/trials/{mvt['id']}").json()
    # Pressed at 86 or a level or two later (or the virtual participant stopped by itself above 90): the
    # tolerated maximum is the last level held whole before the stop, and the screen shows it.
    assert 84 <= tolerated <= 90
    assert session["tolerated_max"] == tolerated == mvt["result"]["tolerated_max"]
    held = [lv["intensity"] for lv in mvt["result"]["levels"] if lv["held"]]
    assert max(held) == tolerated
    assert "participant_stop" in mvt["result"]["ended_by"] or "tolerance" in mvt["result"]["ended_by"]

    flows.identify(page, screenshots=True)
    shot(page, "08-identification-result")
    with server.client() as c:
        ident_trial = c.get(f"/api/trials?session_id={sid}&kind=identification").json()["items"][0]
        report = c.get(f"/api/trials/{ident_trial['id']}").json()["result"]["identification"]
    summary = page.locator("#ident-summary").inner_text()
    assert f"{report['irc']['f_max']:.2f} N" in summary and f"{report['tau']:.3f} s" in summary
    rows = page.locator("#fit-table tbody tr")
    expect(rows).to_have_count(len(report["irc"]["fit_table"]))
    expect(rows.nth(report["irc"]["order"] - 1)).to_contain_text("(chosen)")

    # Tracking is enabled only after a preview of exactly these settings.
    page.locator("#step-tracking").click()
    expect(page.get_by_role("button", name="Start trial on the participant")).to_be_disabled()
    flows.preview(page, "step 10 N")
    shot(page, "09-tuning-preview")
    step_trial = flows.run_trial(page)
    shot(page, "10-tracking-step-result")

    flows.preview(page, "sine 10 N / 8 s")
    sine_trial = flows.run_trial(page)
    page.get_by_label("Notes", exact=True).last.fill("sine trial, arm relaxed")
    page.get_by_label(re.compile("Pain rating")).last.fill("2")
    page.get_by_role("button", name="Save notes and pain rating").last.click()
    expect(page.locator("#tracking-result").get_by_text("Saved.")).to_be_visible()
    shot(page, "11-tracking-sine-result")

    with server.client() as c:
        trials = {t["id"]: t for t in c.get(f"/api/trials?session_id={sid}").json()["items"]}
    assert trials[step_trial]["status"] == "completed" and trials[sine_trial]["status"] == "completed"
    assert trials[step_trial]["parameters"]["reference"] == {"kind": "step", "amplitude": 10}
    assert trials[sine_trial]["parameters"]["reference"] == {"kind": "sine", "amplitude": 10, "period_s": 8}
    assert trials[sine_trial]["pain_rating"] == 2 and trials[sine_trial]["notes"] == "sine trial, arm relaxed"
    for tid in (step_trial, sine_trial):
        assert trials[tid]["metrics"]["mean"] >= 0

    # Review the step trial: plot, statistics with the paper's definitions, events, downloads.
    page.goto(f"/#/trials/{step_trial}")
    expect(page.locator("#review-plot .main-svg").first).to_be_visible()
    mean = trials[step_trial]["metrics"]["mean"]
    expect(page.locator("td[data-metric=mean]")).to_have_text(f"{mean:.3f} N")
    expect(page.get_by_text("maximum of |e|")).to_be_visible()
    shot(page, "12-trial-review")
    with page.expect_download() as info:
        page.get_by_role("link", name="Download CSV").click()
    csv_path = tmp_path / "trial.csv"
    info.value.save_as(csv_path)
    text = csv_path.read_text()
    assert text.startswith("#")
    header = next(line for line in text.splitlines() if not line.startswith("#"))
    for column in ("t_s", "reference_n", "force_n", "stimulation", "z1", "flags"):
        assert column in header.split(",")
    rows = [line for line in text.splitlines() if line and not line.startswith("#")][1:]
    assert len(rows) == trials[step_trial]["sample_count"] > 0

    page.goto(f"/#/participants/{pid}")
    expect(page.locator("#model-history-plot .main-svg").first).to_be_visible()
    shot(page, "13-participant-page")

    flows.close_session(server, sid)
    page.get_by_role("button", name="Log out").click()
    expect(page.get_by_role("heading", name="Log in")).to_be_visible()
    expect(page.locator("#who")).to_have_text("Not logged in")
    with server.client(CLINICIAN) as c:
        assert c.get("/api/auth/me").status_code == 200  # another log-in is unaffected
    # The browser's own log-in is gone: going back to a screen asks to log in.
    page.goto(f"/#/trials/{step_trial}")
    expect(page.get_by_role("heading", name="Log in")).to_be_visible()
