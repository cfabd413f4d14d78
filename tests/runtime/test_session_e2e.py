"""A whole session at speed 0 on the paper participant, through the same control loop as production (in
a thread, on virtual time): max-voltage test -> identification (fitted here, as the web process's worker
pool does) -> tracking, with the science issues' figures (tests/science: identification under the paper's
input disturbance; hybrid ADRC on the 10 N step and the 15 N sine)."""

from __future__ import annotations

import numpy as np
import pytest

from fesdash.devices.participants import load_participant
from fesdash.runtime.process import ControlConfig
from fesdash.runtime.station import StationClient
from fesdash.science.identification import identify
from tests.runtime.doubles import ListSink

ENDS = ("procedure_finished", "procedure_aborted")


@pytest.fixture(scope="module")
def session():
    sink = ListSink()
    client = StationClient(ControlConfig(speed=0.0), [sink], in_thread=True).start()
    client.open_session(1, "virtual", "paper")
    yield client, sink
    client.shutdown()


def run(client, start, trial_id, timeout_s=120.0) -> dict:
    start()
    end = client.wait_for_event(ENDS, trial_id, timeout_s=timeout_s)
    assert end is not None, f"trial {trial_id} did not end"
    return end


def test_the_paper_protocol_end_to_end(session):
    client, sink = session
    truth = load_participant("paper")

    mvt = run(client, lambda: client.start_max_voltage_test(1), 1)
    assert mvt["kind"] == "procedure_finished"
    assert mvt["result"]["tolerated_max"] == truth.tolerated_max     # the virtual participant stopped it

    ident = run(client, lambda: client.start_identification(2, "full"), 2)
    assert ident["kind"] == "procedure_finished"
    r = ident["result"]
    assert max(r["u"]) <= truth.tolerated_max
    result = identify(np.array(r["u"]), np.array(r["force_n"]), r["period_s"], alignment=r["alignment"])
    found = result.model
    assert abs(found.tau_s - 0.1) <= 0.020
    assert found.lad.a1 == pytest.approx(2.0, rel=0.10) and found.lad.a0 == pytest.approx(1.5, rel=0.10)
    assert found.irc.f_max_n == pytest.approx(truth.model.irc.f_max_n, rel=0.10)
    assert found.irc.f_max_n < truth.model.irc.f_max_n               # the disturbance lowers it
    model = found.to_json()

    step = run(client, lambda: client.start_tracking("step", "hybrid-adrc", None,
                                                      {"kind": "step", "amplitude": 10}, 7.0, model), "step")
    sine = run(client, lambda: client.start_tracking("sine", "hybrid-adrc", None,
                                                      {"kind": "sine", "amplitude": 15, "period_s": 8}, 16.0,
                                                      model), "sine")
    assert step["kind"] == sine["kind"] == "procedure_finished"
    ms, mn = step["result"]["metrics"], sine["result"]["metrics"]
    assert ms["window_s"] == [2.0, 7.0] and mn["window_s"] == [2.0, 16.0]
    # The science issue's figures (mean <= 0.15 N, max <= 0.8 N on the step), through the gate's default
    # slew limit (full range in 0.25 s), which clips the rises of the controller's tick-to-tick jitter but
    # not its falls: the preset is tuned for that limit (science.tuning, ``slew_per_s``).
    assert ms["mean"] <= 0.15 and ms["max"] <= 0.8, ms
    assert mn["mean"] <= 0.3, mn

    client.wait_for_event("procedure_finished", "sine")
    records = [s for s in sink.samples if s["trial_id"] == "step"]
    assert len([s for s in records if s["reference_n"] is not None]) == 701
    after_test = [s["stimulation"] for s in sink.samples if s["trial_id"] not in (1, None)]
    assert max(after_test) <= truth.tolerated_max     # (the test itself went one step above it, by design)
    print("identified", result.to_json()["tau"], result.to_json()["lad"], found.irc.f_max_n)
    print("step", ms)
    print("sine", mn)
    assert [s["seq"] for s in sink.samples] == list(range(len(sink.samples)))   # nothing lost at speed 0


def test_a_reference_above_the_identified_f_max_is_refused(session):
    client, _ = session
    from fesdash.runtime.events import StationRefused

    model = load_participant("paper").model.to_json()
    status = client.refresh_status()
    if not status["max_voltage_done"]:
        run(client, lambda: client.start_max_voltage_test("m2"), "m2")
    with pytest.raises(StationRefused, match="more than this participant can give") as info:
        client.start_tracking("x", "pid", None, {"kind": "step", "amplitude": 26}, 7.0, model)
    assert info.value.code == 422
