"""The live plot receives the stream: the points on screen are the samples the server sent (and stored),
within the sliding window, on fixed axis ranges; drawing pauses while the tab is hidden."""

from __future__ import annotations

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


def test_points_on_screen_are_the_samples_sent(page, server):
    pid, sid = flows.prepare_session_via_api(server, "E2E-LIVE")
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
    flows.close_session(server, sid)
