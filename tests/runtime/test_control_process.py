"""The control process proper (spawned): acknowledged commands, e-stop across the process boundary,
the stimulator at zero when the web process dies, the station faulted when the control process dies,
and the device stopping by itself when the loop hangs (its keep-alive is fed from the tick)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fesdash.runtime.events import StationRefused
from fesdash.runtime.process import ControlConfig
from fesdash.runtime.station import StationClient
from tests.conftest import REPO_ROOT
from tests.runtime.doubles import ListSink

DOUBLES = "tests.runtime.doubles:DoubleOpener"


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "\nState:\tZ" in state


def _start() -> StationClient:
    sink = ListSink()
    c = StationClient(ControlConfig(period_s=0.01, speed=1.0, opener=DOUBLES, realtime=False), [sink]).start()
    c.sink = sink
    return c


@pytest.fixture(scope="module")
def client():
    """One control process for the tests that leave it usable (each opens its own session)."""
    c = _start()
    yield c
    c.shutdown()


def test_commands_are_acknowledged_or_refused_with_a_reason(client):
    assert client.alive and client.pid != os.getpid()
    status = client.open_session("s1", "virtual")
    assert status["state"] == "idle" and status["session_id"] == "s1" and status["is_virtual"] is True
    with pytest.raises(StationRefused) as info:
        client.start_tracking("t", "pid", None, {"kind": "step", "amplitude": 5}, 7.0, None)
    assert info.value.code == 409 and "max-voltage test" in info.value.reason
    with pytest.raises(StationRefused) as info:
        client.start_max_voltage_test("t", start=-3)
    assert info.value.code == 422 and "start" in info.value.reason
    with pytest.raises(StationRefused, match="Unknown limit"):
        client.set_limits(voltage=3)
    assert client.set_limits(clinician_cap=50.0)["limits"]["clinician_cap"] == 50.0
    assert client.start_max_voltage_test("t1", start=20.0) == {"trial_id": "t1"}
    assert client.wait_for_event("procedure_started", "t1", timeout_s=5) is not None


def fresh_session(client) -> None:
    """Stop whatever the previous test left running and open a new session."""
    client.stop()
    deadline = time.monotonic() + 5
    while client.refresh_status()["state"] == "stimulating" and time.monotonic() < deadline:
        time.sleep(0.02)
    client.open_session("s1", "virtual")


def test_estop_crosses_the_boundary_at_once_and_latches(client):
    fresh_session(client)
    client.start_max_voltage_test("e1", start=20.0)
    deadline = time.monotonic() + 5
    while client.refresh_status()["intensity"] <= 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    mark = len(client.events)
    answer = client.estop("keyboard")
    assert answer["accepted"] and answer["sent"]
    latency = client.wait_for_event("estop_latency", timeout_s=5, since=mark)
    assert latency is not None and latency["latency_s"] < 0.5
    aborted = client.wait_for_event("procedure_aborted", "e1", timeout_s=5)
    assert "Emergency stop (keyboard)" in aborted["reason"]
    st = client.refresh_status()
    assert st["state"] == "estop" and st["intensity"] == 0.0
    with pytest.raises(StationRefused, match="latched"):
        client.start_max_voltage_test("e2", start=20.0)
    assert client.release_estop("dr-a")["state"] == "idle"


def test_estop_is_never_blocked_by_a_command_in_flight(client):
    fresh_session(client)
    with client._cmd_lock:                            # a command holds the pipe
        t = time.perf_counter()
        assert client.estop("api")["accepted"]
        assert time.perf_counter() - t < 0.1
    assert client.wait_for_event("estop", timeout_s=5, predicate=lambda e: e.get("source") == "api")
    client.release_estop("dr-a")


def test_the_station_is_faulted_when_the_control_process_dies():
    client = _start()
    try:
        _faulted_when_killed(client)
    finally:
        client.shutdown()


def _faulted_when_killed(client):
    client.open_session("s1", "virtual")
    os.kill(client.pid, signal.SIGKILL)
    assert client.wait_for_event("fault", timeout_s=5, predicate=lambda e: "not running" in e["reason"])
    st = client.status()
    assert st["state"] == "fault" and st["alive"] is False and "not running" in st["fault_reason"]
    assert client.sink.events[-1]["kind"] == "fault"
    with pytest.raises(StationRefused) as info:
        client.start_max_voltage_test("t")
    assert info.value.code == 409
    assert not client.estop("api")["accepted"]
    client.restart()
    assert client.alive and client.refresh_status()["session_id"] is None


def test_shutdown_zeroes_and_ends_the_process():
    c = _start()
    c.open_session("s1", "virtual")
    pid = c.pid
    c.shutdown()
    assert not c.alive and _gone(pid)
    kinds = c.sink.kinds()
    assert "session_closed" in kinds and "shutdown" in kinds
    assert not any(e["kind"] == "fault" for e in c.sink.events)   # a shutdown is not a death
    with pytest.raises(StationRefused):
        c.status_now = c.refresh_status()


def test_killing_the_parent_leaves_the_stimulator_at_zero_within_a_tick(tmp_path):
    log = tmp_path / "stim.log"
    env = {**os.environ, "RUNTIME_TEST_STIM_LOG": str(log), "PYTHONPATH": str(REPO_ROOT)}
    parent = subprocess.Popen([sys.executable, "-m", "tests.runtime.parent_script"], cwd=REPO_ROOT, env=env,
                              stdout=subprocess.PIPE, text=True)
    try:
        line = parent.stdout.readline()
        assert line.startswith("stimulating"), line
        child = int(line.split()[1])
        time.sleep(0.05)
        killed_at = time.monotonic()
        parent.kill()
        parent.wait(5)
        deadline = time.monotonic() + 5
        while not _gone(child) and time.monotonic() < deadline:
            time.sleep(0.005)
        assert _gone(child), "the control process outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
    entries = [tuple(map(float, row.split())) for row in log.read_text().splitlines()]
    assert any(v > 0 for _, v in entries if _ < killed_at)            # it was stimulating
    after = [(t, v) for t, v in entries if t >= killed_at]
    assert after and after[-1][1] == 0.0                              # it ends at zero
    first_zero = next(t for t, v in after if v == 0.0)
    assert all(v == 0.0 for t, v in after if t >= first_zero)         # and stays there
    # within one tick of the kill (10 ms), plus the OS's time to close the pipe and wake the loop
    print(f"zero {1000 * (first_zero - killed_at):.1f} ms after the kill")
    assert first_zero - killed_at < 0.05, first_zero - killed_at
