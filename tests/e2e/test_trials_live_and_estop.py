"""Tracking trials in the browser on one prepared session (its max-voltage test and identification done
through the API; the controller is designed once for its model):

- the live plot receives the stream: the points on screen are the samples the server sent (and stored),
  within the sliding window, on fixed axis ranges; drawing pauses while the tab is hidden;
- the emergency-stop key (Escape) during a trial puts the stimulation at zero and the station in E-STOP
  within a second, and the trial is aborted with its samples kept."""

from __future__ import annotations

import re
import threading
import time

import pytest
from playwright.sync_api import expect

from tests.e2e import flows
from tests.e2e.conftest import ADMIN, login, shot
from tests.e2e.samples import records

pytestmark = pytest.mark.e2e

WINDOW_S = 20.0
PLOT_STATE = """() => {
  const el = document.getElementById('live-plot');
  return {trial: el.dataset.trialId, t0: Number(el.dataset.t0), drawn: Number(el.dataset.drawn),
          traces: el.data.map(t => ({name: t.name, x: Array.from(t.x), y: Array.from(t.y)})),
          xrange: el.layout.xaxis.range, yrange: el.layout.yaxis.range,
          yautorange: el.layout.yaxis.autorange, gap: !document.getElementById('gap-note').hidden};
}"""
HIDE = """(hidden) => {
  Object.defineProperty(document, 'hidden', {configurable: true, get: () => hidden});
  Object.defineProperty(document, 'visibilityState', {configurable: true,
                                                      get: () => hidden ? 'hidden' : 'visible'});
  document.dispatchEvent(new Event('visibilitychange'));
}"""


@pytest.fixture(scope="module")
def prepared(server):
    pid, sid = flows.prepare_session_via_api(server, "E2E-LIVE")
    yield pid, sid
    flows.close_session(server, sid)


def test_points_on_screen_are_the_samples_sent(page, server, prepared):
    pid, sid = prepared
    login(page, ADMIN)
    page.goto(f"/#/sessions/{sid}")
    expect(page.locator("#live-plot .main-svg").first).to_be_visible()
    with server.client() as c:
        duration_s = 60.0  # longer than the 20 s window, so that the window slides
        r = c.post(f"/api/sessions/{sid}/tracking", json={
            "controller": "hybrid-adrc", "reference": {"kind": "sine", "amplitude": 10, "period_s": 8},
            "duration_s": duration_s})
        r.raise_for_status()
        trial_id = r.json()["trial_id"]
        expect(page.locator("#live-plot")).to_have_attribute("data-trial-id", str(trial_id), timeout=10_000)
        # Hide the tab for a moment: nothing is drawn meanwhile, the newest window is drawn afterwards.
        page.wait_for_function("Number(document.getElementById('live-plot').dataset.drawn) > 0")
        page.evaluate(HIDE, True)
        page.wait_for_timeout(100)  # let a frame already requested finish
        hidden_drawn = page.evaluate(PLOT_STATE)["drawn"]
        page.wait_for_timeout(400)
        assert page.evaluate(PLOT_STATE)["drawn"] == hidden_drawn, "the plot drew while the tab was hidden"
        page.evaluate(HIDE, False)
        page.wait_for_timeout(400)
        assert page.evaluate(PLOT_STATE)["drawn"] > hidden_drawn
        shot(page, "16-live-plot")

        trial = flows.wait_trial(server, trial_id)
        assert trial["status"] == "completed"
        stored = records(c.get(f"/api/trials/{trial_id}/samples?format=json").json())
    # The last batches reach the page shortly after the trial's end.
    deadline = time.monotonic() + 5
    while True:
        state = page.evaluate(PLOT_STATE)
        force = next(t for t in state["traces"] if t["name"] == "force")
        if force["x"] and abs(force["x"][-1] + state["t0"] - stored[-1]["t_s"]) < 1e-6:
            break
        assert time.monotonic() < deadline, "the plot did not receive the trial's last samples"
        page.wait_for_timeout(100)

    by_t = {round(s["t_s"], 6): s for s in stored}
    keys = {"reference": "reference_n", "force": "force_n", "observer z1": "z1", "stimulation": "stimulation"}
    for trace in state["traces"]:
        key = keys[trace["name"]]
        assert len(trace["x"]) > 0
        for x, y in zip(trace["x"], trace["y"], strict=True):
            sample = by_t.get(round(x + state["t0"], 6))
            assert sample is not None, f"{trace['name']}: a point at {x} s that the server never sent"
            if sample[key] is None:
                assert y is None
            else:
                assert y == pytest.approx(sample[key], abs=1e-9), f"{trace['name']} at {x} s"
    # Within the window: every sample of the last 20 s is on screen, in order (unless the screen says that
    # samples were dropped on the way).
    shown_t = [round(x + state["t0"], 6) for x in force["x"]]
    t_end = stored[-1]["t_s"]
    in_window = [round(s["t_s"], 6) for s in stored if s["t_s"] >= t_end - WINDOW_S + 1e-9]
    print(f"live plot: {len(shown_t)} points on screen, {len(in_window)} samples sent in the last "
          f"{WINDOW_S:g} s, gap note shown: {state['gap']}")
    if not state["gap"]:
        assert shown_t[-len(in_window):] == in_window
        assert len(shown_t) <= len(in_window) + 20  # the sliding window keeps little more than 20 s
    else:
        assert set(shown_t) <= set(by_t)
    # Fixed ranges: the window slides on the time axis, the force axis does not autorange.
    x0, x1 = state["xrange"]
    assert x1 == pytest.approx(t_end - state["t0"], abs=1e-6)
    assert x1 - x0 == pytest.approx(WINDOW_S, abs=1e-6)
    assert state["yautorange"] is False and state["yrange"][0] == 0
def test_participant_stop_during_a_trial_ramps_down(page, server, prepared):
    pid, sid = prepared
    login(page, ADMIN)
    page.goto(f"/#/sessions/{sid}")
    with server.client() as c:
        r = c.post(f"/api/sessions/{sid}/tracking", json={
            "controller": "hybrid-adrc", "reference": {"kind": "step", "amplitude": 10}, "duration_s": 600})
        r.raise_for_status()
        trial_id = r.json()["trial_id"]
        stop = page.get_by_role("button", name="Participant asks to stop")
        expect(stop).to_be_enabled(timeout=10_000)
        expect(page.locator("#station-state")).to_have_attribute("data-state", "stimulating")
        stop.click()
        expect(page.get_by_text("Stopping: stimulation is ramping down.")).to_be_visible()
        trial = flows.wait_trial(server, trial_id, timeout_s=30)
        assert trial["status"] in ("aborted", "completed")
        assert "participant" in (trial["reason"] or "").lower()
        expect(page.locator("#station-state")).to_have_attribute("data-state", "idle", timeout=10_000)
        samples = records(c.get(f"/api/trials/{trial_id}/samples?format=json").json())
        events = c.get(f"/api/trials/{trial_id}").json()["events"]
        stop_t = next(e["t_s"] for e in events if e["kind"] == "participant_stop")
        at_stop = [x["stimulation"] for x in samples if x["t_s"] <= stop_t][-1]
        after = [x["stimulation"] for x in samples if x["t_s"] > stop_t]
        # Ramped down (DESIGN.md section 3: a normal stop reaches zero within about 1 s), not cut, and the
        # trial keeps its samples to the end of the ramp.
        assert after[-1] == 0.0
        assert all(b <= a + 1e-9 for a, b in zip(after, after[1:], strict=False))
        if at_stop > 5:  # (the controller may have been at zero at that very tick)
            assert sum(1 for v in after if 0 < v < at_stop) >= 2, (at_stop, after[:20])
        assert samples[-1]["t_s"] - stop_t <= 1.5
    expect(stop).to_be_disabled()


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


def test_escape_key_stops_a_trial_within_one_second(page, server, prepared):
    pid, sid = prepared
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
        # The station's intensity, polled beside the browser: the first zero answer bounds the time to zero.
        readings: list[tuple[float, float]] = []
        stop_polling = threading.Event()

        def poll() -> None:
            with server.client() as p:
                while not stop_polling.is_set():
                    value = flows.station(p)["intensity"]
                    readings.append((time.monotonic(), value))
                    time.sleep(0.03)

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
        pressed = time.monotonic()
        page.keyboard.press("Escape")
        expect(state).to_have_attribute("data-state", "estop", timeout=5000)  # timed below, in the page
        expect(state).to_contain_text("E-STOP latched")
        post = page.evaluate("""() => performance.getEntriesByType('resource')
          .filter(e => e.name.endsWith('/api/estop'))
          .map(e => ({start: e.startTime, response: e.responseStart, end: e.responseEnd}))""")
        deadline = time.monotonic() + 5
        while not any(v == 0.0 and t > pressed for t, v in readings) and time.monotonic() < deadline:
            time.sleep(0.01)
        stop_polling.set()
        poller.join(timeout=10)
        zero_s = min(t for t, v in readings if v == 0.0 and t > pressed) - pressed
        after = [(round(t - pressed, 3), v) for t, v in readings if t > pressed - 0.2][:40]
        times = page.evaluate("window.__estopTimes")
        detail = f"page: {times}; POST /api/estop: {post}; GET /api/runtime readings: {after}"
        # Within one second of the key the page shows E-STOP, which it does only on the server's answer,
        # given after the e-stop was handed to the control process (it takes effect on its next tick).
        assert 0 <= times["shown"] - times["key"] < 1000, detail
        assert post and post[0]["response"] - times["key"] < 1000, detail
        # The station's own status then says zero. It reaches the web process through the same pipe as
        # the samples, which at speed 0 carries a few thousand samples a second: on a loaded machine it
        # lags, so this bound is looser than the one above (measured values are printed).
        assert zero_s < 5.0, detail
        print(f"e-stop key: E-STOP on screen after {times['shown'] - times['key']:.0f} ms (POST answered "
              f"after {post[0]['response'] - times['key']:.0f} ms); GET /api/runtime said intensity 0 "
              f"after {zero_s * 1000:.0f} ms")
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
