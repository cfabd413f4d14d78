"""A hung tick stops the device by itself: the keep-alive is fed from the tick only, so a loop frozen in
the middle of a tick stops feeding it and the virtual stimulator's watchdog (like ScienceMode2's 1.2 s)
sets it to zero; when the loop comes back the station faults and nothing restarts."""

from __future__ import annotations

import threading

from fesdash.devices.participants import load_participant
from fesdash.devices.virtual import VirtualParticipant
from fesdash.runtime.core import DeviceSet
from tests.runtime.conftest import Rig


def test_a_frozen_loop_stops_the_virtual_device_through_the_missing_keep_alive():
    rig = Rig()
    holder = {}

    def opener(device, participant, clock, period_s):
        vp = holder["vp"] = VirtualParticipant(load_participant("paper"), clock, period_s, seed=2)
        vp.stimulator.open()
        return DeviceSet(vp.stimulator, vp.sensor, vp.button, True)

    rig.station.opener = opener
    rig.open()
    vp = holder["vp"]
    rig.cmd("start_max_voltage_test", trial_id=1, start=30.0, step_duration_s=5.0)
    rig.tick(50 + 20)
    assert vp.intensity == 30.0

    proc = rig.station.procedure
    inner = proc.on_step
    entered, release = threading.Event(), threading.Event()

    def hung_step(*args):
        entered.set()
        release.wait(10)                      # the tick hangs here
        return inner(*args)

    proc.on_step = hung_step
    loop = threading.Thread(target=rig.tick)
    loop.start()
    assert entered.wait(5)
    clock = rig.station.clock
    clock.advance(1.0)                        # time goes on while the loop is frozen
    vp.catch_up()
    assert vp.intensity == 30.0               # within the watchdog's 1.2 s
    clock.advance(0.3)
    vp.catch_up()
    assert vp.intensity == 0.0                # the device stopped by itself
    release.set()
    loop.join(5)
    assert vp.intensity == 0.0                # the hung tick's late write does not restart it
    rig.tick()
    assert vp.intensity == 0.0
    assert "watchdog" in (rig.station.gate.fault_reason or "")
    aborted = [e for e in rig.sink.events if e["kind"] == "procedure_aborted"]
    assert aborted and "watchdog" in aborted[0]["reason"]
    rig.tick(100)
    assert vp.intensity == 0.0 and rig.station.state() == "fault"
