"""Issue 11's guarantees at the seam between the web process and the control process, on the station
itself: commands with deadlines, bounded procedures, limits that belong to the session, the e-stop latch
on disk, and a fault that can be cleared without an e-stop (docs/safety.md)."""

from __future__ import annotations

import json
import pickle
import socket
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fesdash.runtime import messages as msg
from fesdash.runtime.events import StationRefused
from fesdash.runtime.gate import DEFAULT_MAX_STIMULATION_S, MAX_STIMULATION_S_LIMIT
from fesdash.runtime.latch import EstopLatchFile
from fesdash.runtime.procedures.max_voltage import MAX_LEVELS, staircase_levels, staircase_size
from fesdash.runtime.process import ControlConfig
from fesdash.runtime.station import StationClient
from tests.runtime.conftest import Rig
from tests.runtime.doubles import ListSink

DOUBLES = "tests.runtime.doubles:DoubleOpener"


def _client(**config) -> StationClient:
    sink = ListSink()
    c = StationClient(ControlConfig(period_s=0.01, speed=1.0, opener=DOUBLES, realtime=False, **config),
                      [sink], in_thread=True).start()
    c.sink = sink
    return c


# ------------------------------------------------------------------------------- typed messages
def test_messages_cross_the_pipe_intact_and_unchanged_stays_itself():
    command = msg.SetLimits(clinician_cap=40.0, force_cap_n=None)
    back = pickle.loads(pickle.dumps(msg.Request(7, command, 123.0)))
    assert back == msg.Request(7, command, 123.0)
    assert back.command.max_stimulation_s is msg.UNCHANGED
    assert back.command.changes() == {"clinician_cap": 40.0, "force_cap_n": None}


def test_a_station_dispatches_on_the_message_type_and_refuses_anything_else(rig):
    rig.open()
    assert rig.station.handle(msg.GetStatus())["state"] == "idle"
    with pytest.raises(StationRefused) as info:
        rig.station.handle(object())  # type: ignore[arg-type]
    assert info.value.code == 422


# ----------------------------------------------------------------------------- deadlines
def test_a_command_taken_after_its_deadline_is_refused_and_the_trial_is_announced_refused():
    client = _client()
    try:
        client.open_session(1, "virtual")
        since = len(client.events)
        # A request whose deadline passed before the control process took it (as when the web side gave
        # up after its timeout): sent by hand on the command pipe, as StationClient does.
        with client._cmd_lock:
            client._cmd.send(msg.Request(10_000, msg.StartMaxVoltageTest(42, start=10.0),
                                         time.monotonic() - 0.001))
            assert client._cmd.poll(5.0)
            reply = client._cmd.recv()
        assert reply.id == 10_000 and reply.ok is False and reply.payload.code == 504
        assert "after its deadline" in reply.payload.reason
        refused = client.wait_for_event("procedure_refused", 42, timeout_s=5.0, since=since)
        assert refused is not None and refused["code"] == 504
        time.sleep(0.2)
        status = client.refresh_status()
        assert status["procedure"] is None and status["intensity"] == 0.0   # nothing was started
        assert not [e for e in client.events[since:] if e["kind"] == "procedure_started"]
    finally:
        client.shutdown()


def test_a_refused_start_is_announced_with_its_trial_id(rig):
    rig.open()
    with pytest.raises(StationRefused):
        rig.cmd("start_tracking", trial_id=5, controller="pid", reference_json={"kind": "step",
                                                                                "amplitude": 5},
                duration_s=7.0)
    refused = [e for e in rig.sink.events if e["kind"] == "procedure_refused"]
    assert refused and refused[-1]["trial_id"] == 5 and "max-voltage test" in refused[-1]["reason"]


# ------------------------------------------------------------------------ bounded procedures
@given(start=st.floats(0.1, 50), step=st.floats(0.5, 30), ceiling=st.floats(0.1, 100))
def test_staircase_size_counts_the_levels_without_building_them(start, step, ceiling):
    if start > ceiling:
        return
    assert staircase_size(start, step, ceiling) == len(staircase_levels(start, step, ceiling))


def test_a_tiny_step_is_refused_naming_the_bound_before_anything_is_built(rig):
    rig.open()
    started = time.process_time()
    with pytest.raises(StationRefused) as info:
        rig.cmd("start_max_voltage_test", trial_id=1, start=1.0, step=1e-5, ceiling=100.0)
    assert info.value.code == 422 and f"at most {MAX_LEVELS}" in info.value.reason
    assert "step" in info.value.reason
    # 1e7 levels built would take seconds of CPU; counted, the refusal is immediate.
    assert time.process_time() - started < 0.5
    with pytest.raises(StationRefused) as info:
        rig.cmd("start_max_voltage_test", trial_id=1, start=1.0, step=1.0, step_duration_s=30.0, ceiling=90)
    assert info.value.code == 422 and "at most 1800 s" in info.value.reason


# ------------------------------------------------------------------- limits belong to a session
def test_limits_of_one_session_do_not_leak_into_the_next(rig):
    rig.open(session_id=1)
    rig.cmd("set_limits", clinician_cap=20.0, max_stimulation_s=60.0, force_cap_n=15.0)
    limits = rig.station.status()["limits"]
    assert (limits["clinician_cap"], limits["max_stimulation_s"], limits["force_cap_n"]) == (20.0, 60.0, 15.0)
    rig.cmd("close_session")
    rig.open(session_id=2)
    limits = rig.station.status()["limits"]
    assert limits["clinician_cap"] is None and limits["force_cap_n"] is None
    assert limits["max_stimulation_s"] == DEFAULT_MAX_STIMULATION_S
    gate = rig.station.gate
    assert gate.clinician_cap is None and gate.max_stimulation_s == DEFAULT_MAX_STIMULATION_S


def test_limits_need_an_open_session_and_the_dose_limit_is_bounded(rig):
    with pytest.raises(StationRefused) as info:
        rig.cmd("set_limits", clinician_cap=20.0)
    assert info.value.code == 409 and "No session" in info.value.reason
    rig.open()
    for value in (1e308, MAX_STIMULATION_S_LIMIT + 1):
        with pytest.raises(StationRefused) as info:
            rig.cmd("set_limits", max_stimulation_s=value)
        assert info.value.code == 422 and "max_stimulation_s" in info.value.reason
    assert rig.station.gate.max_stimulation_s == DEFAULT_MAX_STIMULATION_S
    rig.cmd("set_limits", max_stimulation_s=MAX_STIMULATION_S_LIMIT)
    assert rig.station.gate.max_stimulation_s == MAX_STIMULATION_S_LIMIT


# ----------------------------------------------------------------------------- e-stop latch
def test_the_latch_file_is_atomic_and_a_file_that_cannot_be_read_still_latches(tmp_path):
    store = EstopLatchFile(tmp_path)
    assert store.load() is None
    store.save("api")
    assert json.loads((tmp_path / "estop.latch").read_text())["source"] == "api"
    assert store.load() == "api" and not (tmp_path / "estop.latch.tmp").exists()
    (tmp_path / "estop.latch").write_bytes(b"\x00garbage")
    assert store.load() is not None          # when in doubt, stay stopped
    store.clear()
    assert store.load() is None


def test_an_estop_survives_a_restart_of_the_control_process_until_released(tmp_path):
    client = _client(state_dir=str(tmp_path))
    try:
        client.open_session(1, "virtual")
        client.estop("dashboard")
        deadline = time.monotonic() + 0.1
        while not (tmp_path / "estop.latch").exists() and time.monotonic() < deadline:
            time.sleep(0.002)
        assert (tmp_path / "estop.latch").exists(), "the latch was not on disk within 100 ms"
    finally:
        client.shutdown()
    again = _client(state_dir=str(tmp_path))      # the next run of the control process
    try:
        assert again.refresh_status()["state"] == "estop"
        restored = again.wait_for_event("estop", timeout_s=2.0)
        assert restored is not None and restored.get("restored") is True and restored["source"] == "dashboard"
        again.open_session(2, "virtual")             # a new session is latched too
        with pytest.raises(StationRefused, match="emergency stop is latched"):
            again.start_max_voltage_test(3)
        again.release_estop("dr-test")
        assert again.refresh_status()["state"] == "idle"
        assert not (tmp_path / "estop.latch").exists()
    finally:
        again.shutdown()
    third = _client(state_dir=str(tmp_path))
    try:
        assert third.refresh_status()["state"] == "idle"   # released means released, across restarts too
    finally:
        third.shutdown()


def test_the_local_estop_socket_latches_the_station_without_the_web_process(tmp_path):
    path = str(tmp_path / "estop.sock")
    client = _client(estop_socket=path)
    try:
        client.open_session(1, "virtual")
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind("")                     # an autobound address, so that the station can answer
        sock.settimeout(2.0)
        sock.sendto(b"cli", path)
        answer, _ = sock.recvfrom(64)
        sock.close()
        assert answer == b"estop"
        assert client.refresh_status()["estop_source"] == "cli"
    finally:
        client.shutdown()


# ---------------------------------------------------------------------------------- faults
def test_a_fault_is_cleared_without_an_estop_once_its_cause_is_gone():
    rig = Rig()
    rig.open()
    rig.tick(20)
    rig.cmd("start_max_voltage_test", trial_id=1, start=30.0, step_duration_s=5.0)
    rig.tick(100)
    rig.sensor.silent = True
    rig.tick(20)
    assert rig.station.state() == "fault"
    with pytest.raises(StationRefused, match="still present"):
        rig.cmd("clear_fault", user="dr-test")
    rig.sensor.silent = False
    rig.tick(5)
    with pytest.raises(StationRefused, match="needs the name"):
        rig.cmd("clear_fault", user="")
    assert rig.cmd("clear_fault", user="dr-test")["state"] == "idle"
    assert [e for e in rig.sink.events if e["kind"] == "release"][-1]["cleared"]["estop"] is None
    with pytest.raises(StationRefused, match="no fault"):
        rig.cmd("clear_fault", user="dr-test")


def test_clear_fault_never_releases_an_estop():
    rig = Rig()
    rig.open()
    rig.cmd("estop", source="api")
    with pytest.raises(StationRefused):
        rig.cmd("clear_fault", user="dr-test")
    assert rig.station.state() == "estop"
