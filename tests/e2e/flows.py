"""Steps shared by the browser tests: what a clinician does on the screens, one function per step."""

from __future__ import annotations

import re
import time

from playwright.sync_api import Page, expect

from tests.e2e.conftest import Server, shot

#: Staircase for the tests: levels 70, 71, ..., 100 held 60 s each (the longest hold the station allows;
#: at speed 0 a level lasts a fraction of a second of wall time). The test presses the stop button once
#: the intensity has reached ``stop_at``; fine steps make the result land close to it whatever the delay.
#: The session's stimulation-time limit is raised to allow it.
MVT = {"start": 70, "step": 1, "step_duration_s": 50}   # 31 levels, 1550 s: within the 1800 s bound
#: For sessions prepared through the API: 80, 90, 100 held 2 s; the virtual participant stops by itself
#: above its tolerance of 90.
MVT_QUICK = {"start": 80, "step": 10, "step_duration_s": 2}


def create_participant(page: Page, code: str, screenshots: bool = False) -> int:
    page.goto("/#/participants")
    page.get_by_role("button", name="New participant").click()
    page.get_by_label("Pseudonymous code").fill(code)
    page.get_by_label("Stimulated side").select_option("right")
    page.get_by_label("Birth year").fill("1971")
    page.get_by_label("Condition").fill("healthy volunteer")
    if screenshots:
        shot(page, "02-participant-new")
    page.get_by_role("button", name="Create participant").click()
    expect(page.get_by_role("heading", name=f"Participant {code}")).to_be_visible()
    return int(re.search(r"#/participants/(\d+)", page.url).group(1))


def open_session(page: Page) -> int:
    page.get_by_label("Devices").select_option("virtual")
    page.get_by_label("Virtual participant").fill("paper")
    page.get_by_role("button", name="Open a session").click()
    expect(page.get_by_role("heading", name=re.compile(r"Session #\d+"))).to_be_visible()
    return int(re.search(r"#/sessions/(\d+)", page.url).group(1))


def confirm_checklist(page: Page) -> None:
    page.locator("#step-checklist").click()
    for box in page.locator("#panel-checklist input[type=checkbox]").all():
        box.check()
    page.get_by_role("button", name="Confirm checklist").click()
    expect(page.locator("#step-checklist")).to_have_attribute("data-status", "done")


def tare(page: Page) -> None:
    page.locator("#step-devices").click()
    # (At speed 0 the station ticks only while a procedure runs, so there may be no reading yet.)
    expect(page.locator("#sensor-reading")).to_have_text(re.compile(r"-?\d+\.\d+ N|no reading yet"))
    page.get_by_role("button", name="Tare the force sensor").click()
    expect(page.get_by_text("Sensor tared: the present force is the new zero.")).to_be_visible()
    page.get_by_label("Force cap (N)").fill("40")
    page.get_by_label("Max stimulation time (s)").fill("3600")
    page.get_by_role("button", name="Save limits").click()
    expect(page.get_by_text("Limits saved.")).to_be_visible()


def max_voltage_test(page: Page, server: Server, stop_at: float = 86.0, screenshots: bool = False) -> float:
    """Climb the staircase and press 'Participant asks to stop' once the stimulation reaches ``stop_at``."""
    page.locator("#step-mvt").click()
    page.get_by_text("Staircase settings (optional)").click()
    page.get_by_label("First level").fill(str(MVT["start"]))
    page.get_by_label("Step", exact=True).fill(str(MVT["step"]))
    page.get_by_label("Hold per level (s)").fill(str(MVT["step_duration_s"]))
    page.get_by_role("button", name="Start max-voltage test").click()
    stop = page.get_by_role("button", name=re.compile("Participant asks to stop"))
    expect(stop).to_be_enabled()
    with server.client() as c:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if station(c)["intensity"] >= stop_at:
                break
            time.sleep(0.05)
    stop.click()
    if screenshots:
        shot(page, "06-max-voltage-test")
    expect(page.locator("#step-mvt")).to_have_attribute("data-status", "done", timeout=30_000)
    text = page.locator("#mvt-result").inner_text()
    return float(re.search(r"Tolerated maximum for this session: ([\d.]+)", text).group(1))


def identify(page: Page, screenshots: bool = False) -> None:
    page.locator("#step-identification").click()
    page.get_by_role("button", name="Start identification").click()
    expect(page.locator("#procedure-progress-text")).not_to_have_text("No procedure running.")
    if screenshots:
        page.wait_for_timeout(600)
        shot(page, "07-identification-running")
    expect(page.locator("#step-identification")).to_have_attribute("data-status", "done", timeout=120_000)
    expect(page.locator("#fit-table table")).to_be_visible(timeout=30_000)
    expect(page.locator("#irc-plot .main-svg").first).to_be_visible()
    expect(page.locator("#model-vs-data-plot .main-svg").first).to_be_visible()


def preview(page: Page, preset: str, controller: str = "hybrid-adrc") -> None:
    page.locator("#step-tuning").click()
    page.get_by_label("Controller").select_option(controller)
    page.get_by_role("button", name=preset, exact=True).click()
    page.get_by_role("button", name="Preview on the model").click()
    expect(page.get_by_text("Preview done.")).to_be_visible(timeout=60_000)
    expect(page.locator("#preview-metrics table")).to_be_visible()


def run_trial(page: Page, timeout_ms: int = 120_000) -> int:
    page.locator("#step-tracking").click()
    start = page.get_by_role("button", name="Start trial on the participant")
    expect(start).to_be_enabled()
    before = page.locator("#tracking-result h3").all_inner_texts()
    start.click()
    head = page.locator("#tracking-result h3")
    if before:  # the previous trial's result goes away first
        expect(head).not_to_have_text(before[0])
    expect(head).to_contain_text("completed", timeout=timeout_ms)
    return int(re.search(r"Trial #(\d+)", head.inner_text()).group(1))


def station(c) -> dict:
    """The station's status (GET /api/runtime's "station")."""
    return c.get("/api/runtime").json()["station"] or {}


def prepare_session_via_api(server: Server, code: str) -> tuple[int, int]:
    """A session with its max-voltage test and identification done, through the REST API (for tests
    whose subject is what comes after). Returns (participant_id, session_id)."""
    with server.client() as c:
        p = c.post("/api/participants", json={"code": code})
        p.raise_for_status()
        pid = p.json()["id"]
        s = c.post("/api/sessions", json={"participant_id": pid, "device": "virtual",
                                          "virtual_participant": "paper"})
        s.raise_for_status()
        sid = s.json()["id"]
        r = c.post(f"/api/sessions/{sid}/max-voltage-test", json=MVT_QUICK)
        r.raise_for_status()
        _wait_trial(c, r.json()["trial_id"])  # the virtual participant asks to stop by itself above 90
        r = c.post(f"/api/sessions/{sid}/identification", json={"mode": "full"})
        r.raise_for_status()
        _wait_trial(c, r.json()["trial_id"])
        deadline = time.monotonic() + 60
        while c.get(f"/api/sessions/{sid}").json().get("model") is None:
            assert time.monotonic() < deadline, "the identified model did not appear"
            time.sleep(0.2)
    return pid, sid


def _wait_trial(c, trial_id: int, timeout_s: float = 120) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        t = c.get(f"/api/trials/{trial_id}").json()
        if t["status"] != "running":
            return t
        assert time.monotonic() < deadline, f"trial {trial_id} still running after {timeout_s} s"
        time.sleep(0.1)


def wait_trial(server: Server, trial_id: int, timeout_s: float = 120) -> dict:
    with server.client() as c:
        return _wait_trial(c, trial_id, timeout_s)


def close_session(server: Server, session_id: int) -> None:
    with server.client() as c:
        st = c.get("/api/runtime").json()
        if st.get("state") == "estop":
            c.post("/api/estop/release", json={})
        c.post(f"/api/sessions/{session_id}/close", json={})
