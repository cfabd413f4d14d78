"""The safety gate under random sequences of commands, stops, e-stops, releases, faults and procedure
starts (max-voltage tests, identification and tracking runs, and a procedure whose command the machine
sets to anything, NaN and infinities included) (issue 5, "Done when"). After every tick the test checks,
from what *it* knows (the limits it set, the tolerance the test's events reported, the faults it
injected), never from the gate's own state:

- the device's output is finite, >= 0, <= the device's range and <= the ceiling;
- it never rises by more than the slew limit in one tick;
- it is zero on the tick after an e-stop, or on the tick of a fault while stimulating, and stays zero until
  a release the station accepted;
- a normal stop never rises again and reaches zero within the ramp-down time;
- exactly one write reaches the device per tick, and the keep-alive is fed every tick.
"""

from __future__ import annotations

import math

import hypothesis.strategies as st
from hypothesis import HealthCheck, settings
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from fesdash.devices.participants import load_participant
from fesdash.runtime.events import StationRefused
from fesdash.runtime.monitor import stale_after_s
from fesdash.runtime.procedures.base import REST_HOLD_S, Procedure, Step
from tests.runtime.conftest import PERIOD_S, Rig

DEVICE_MAX = 100.0
SLEW_STEP = DEVICE_MAX / 0.25 * PERIOD_S     # the default: whole range in 0.25 s
RAMP_TICKS = int(round(1.0 / PERIOD_S)) + 2
#: The first silent tick on which the newest sample is older than the input monitor's bound (6 at 100 Hz).
STALE_TICKS = int(stale_after_s(PERIOD_S, PERIOD_S) / PERIOD_S + 1e-9) + 1
EPS = 1e-9
SETTLE_TICKS = int(round(REST_HOLD_S / PERIOD_S))   # every procedure first waits for the muscle to rest

PAPER_MODEL = load_participant("paper").model.to_json()
commands = st.one_of(st.floats(-50, 200), st.sampled_from([math.nan, math.inf, -math.inf, 1e9, 0.0]))


class Scripted(Procedure):
    """A procedure whose command is whatever the state machine last set (it runs until stopped)."""

    def __init__(self, trial_id: str) -> None:
        super().__init__(trial_id=trial_id, period_s=PERIOD_S, kind="scripted")
        self.next_command: float = 0.0

    def on_step(self, t_s, force_n, applied_last, ceiling):
        return Step(self.next_command, reference_n=1.0)


class GateMachine(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.rig = Rig(DEVICE_MAX)
        self.rig.open()
        self.n_trials = 0
        self.scripted: Scripted | None = None
        self.cap: float | None = None
        self.force_cap: float | None = None
        self.tolerated: float | None = None
        self.test_ceiling: float | None = None     # an MVT is running (from its started event)
        self.latched = False                        # an e-stop or fault the test expects to hold
        self.stopping = False                       # a normal stop is ramping down
        self.stop_ticks = 0
        self.pending_zero_reason: str | None = None  # this tick must write zero
        self.stale_ticks = 0
        self.prev_output = 0.0
        self.n_events_seen = 0

    @initialize(levels=st.integers(0, 5), start=st.floats(5, 40), step=st.floats(2, 20),
                command=st.floats(0, 150))
    def tolerance_then_stimulation(self, levels, start, step, command):
        """Most runs begin with a tolerance known and a procedure stimulating, so that the rules that
        follow act on a live output."""
        self.max_voltage_test(start, step, levels, None)
        for _ in range(RAMP_TICKS + 5):
            self._tick()
        self.start_scripted()
        if self.scripted is not None:
            self.scripted.next_command = command

    # --------------------------------------------------------------------------------- helpers
    @property
    def procedure_running(self) -> bool:
        return self.rig.station.procedure is not None

    @property
    def armed(self) -> bool:
        return self.procedure_running or self.prev_output > 0

    def ceiling(self) -> float:
        c = DEVICE_MAX
        if self.test_ceiling is not None:
            c = min(c, self.test_ceiling)
        elif self.tolerated is not None:
            c = min(c, self.tolerated)
        else:
            c = 0.0
        if self.cap is not None:
            c = min(c, self.cap)
        return c

    def _read_events(self):
        for e in self.rig.sink.events[self.n_events_seen:]:
            if e["kind"] == "procedure_started" and e["procedure"] == "max_voltage_test":
                self.test_ceiling = e["parameters"]["ceiling"]
            if e["kind"] in ("procedure_finished", "procedure_aborted"):
                if e["procedure"] == "max_voltage_test":
                    self.test_ceiling = None
                    if e["kind"] == "procedure_finished":
                        self.tolerated = e["result"]["tolerated_max"]
                if self.scripted is not None and e["trial_id"] == self.scripted.trial_id:
                    self.scripted = None
        self.n_events_seen = len(self.rig.sink.events)

    def _expect_zero(self, armed: bool) -> bool:
        """Whether the injected cause must give zero on the coming tick (judged when the tick comes)."""
        reason = self.pending_zero_reason
        if reason is None:
            return False
        if reason == "estop":
            return True
        if reason in ("force cap", "nan", "range") and self.rig.sensor.silent:
            return False  # a silent sensor delivers nothing to judge
        if reason == "invalid command":
            return self.rig.station.procedure is self.scripted and not self.scripted.done and not self.latched
        return armed

    def _tick(self, lateness_s: float = 0.0):
        stim = self.rig.stim
        n_writes, n_alive = len(stim.writes), stim.keep_alives
        armed_before = self.armed
        expect_zero = self._expect_zero(armed_before)
        ceiling_before = self.ceiling()
        self.rig.tick(1, lateness_s)
        out = stim.output
        # one write per tick, keep-alive fed from the tick (unless the write itself failed)
        assert len(stim.writes) == n_writes + 1
        assert stim.keep_alives == n_alive + 1 or stim.fail_writes
        assert math.isfinite(out) and 0.0 <= out <= DEVICE_MAX
        assert out <= max(ceiling_before, self.ceiling()) + EPS, (out, ceiling_before, self.ceiling())
        assert out <= self.prev_output + SLEW_STEP + EPS, (self.prev_output, out)
        if expect_zero:
            assert out == 0.0, self.pending_zero_reason
            self.latched = True
        self.pending_zero_reason = None
        if self.stale_ticks >= STALE_TICKS and armed_before:
            assert out == 0.0, "stale sensor"
            self.latched = True
        if self.latched:
            assert out == 0.0, "latched: zero until a release"
        if self.stopping:
            assert out <= self.prev_output + EPS, "a normal stop never rises"
            self.stop_ticks += 1
            if out == 0.0:
                self.stopping = False
            else:
                assert self.stop_ticks <= RAMP_TICKS, "the ramp-down takes about 1 s"
        self.prev_output = out
        self._read_events()

    # ----------------------------------------------------------------------------------- rules
    @rule(n=st.integers(1, 30))
    def ticks(self, n):
        for _ in range(n):
            self._tick()
            if self.rig.sensor.silent:
                self.stale_ticks += 1

    @rule(start=st.floats(1, 60), step=st.floats(1, 30), levels_before_mark=st.integers(0, 6),
          ceiling=st.one_of(st.none(), st.floats(5, 150)))
    def max_voltage_test(self, start, step, levels_before_mark, ceiling):
        self.n_trials += 1
        try:
            self.rig.cmd("start_max_voltage_test", trial_id=f"t{self.n_trials}", start=start, step=step,
                         step_duration_s=0.1, ceiling=ceiling)
        except StationRefused:
            return
        self._read_events()
        for _ in range(SETTLE_TICKS + 10 * levels_before_mark + 5):
            self._tick()
            if not self.procedure_running:
                return
        try:
            self.rig.cmd("mark_tolerance")
            self.stopping = self.prev_output > 0 and not self.latched
            self.stop_ticks = 0
        except StationRefused:
            pass

    @rule()
    def start_scripted(self):
        self.n_trials += 1
        proc = Scripted(f"t{self.n_trials}")
        try:
            self.rig.station.start_procedure(proc)
        except StationRefused:
            return
        self.scripted = proc
        self.stopping = False

    @rule(controller=st.sampled_from(["pid", "hybrid-adrc", "pid-plain"]), amplitude=st.floats(0.2, 30.0))
    def start_tracking(self, controller, amplitude):
        """A real tracking run (refused without a tolerance or above the reachable force)."""
        self.n_trials += 1
        try:
            self.rig.cmd("start_tracking", trial_id=f"t{self.n_trials}", controller=controller,
                         reference_json={"kind": "step", "amplitude": amplitude}, duration_s=2.0,
                         model_json=PAPER_MODEL)
        except StationRefused:
            return
        self.stopping = False

    @rule()
    def start_identification(self):
        self.n_trials += 1
        try:
            self.rig.cmd("start_identification", trial_id=f"t{self.n_trials}", mode="full")
        except StationRefused:
            return
        self.stopping = False

    @precondition(lambda self: self.scripted is not None)
    @rule(command=commands)
    def set_command(self, command):
        self.scripted.next_command = command
        running = self.rig.station.procedure is self.scripted and not self.scripted.done
        if not math.isfinite(command) and not self.latched and running:
            self.pending_zero_reason = "invalid command"

    @rule()
    def stop(self):
        self.rig.cmd("stop")
        if self.prev_output > 0 and not self.latched:
            self.stopping, self.stop_ticks = True, 0

    @rule()
    def participant_stop(self):
        self.rig.cmd("participant_stop")
        if self.prev_output > 0 and not self.latched:
            self.stopping, self.stop_ticks = True, 0

    @rule()
    def press_button(self):
        button = self.rig.opener.last.button
        button.pressed = not button.pressed
        proc = self.rig.station.procedure
        running = proc is not None and not proc.done
        if button.pressed and running and self.prev_output > 0 and not self.latched:
            self.stopping, self.stop_ticks = True, 0
        if button.pressed and running and self.pending_zero_reason == "invalid command":
            self.pending_zero_reason = None  # the participant's stop ends the procedure before its step
        self._tick()  # the button is read once per tick

    @rule(source=st.sampled_from(["api", "keyboard", "cli"]))
    def estop(self, source):
        stops = self.rig.stim.stops
        self.rig.cmd("estop", source=source)
        assert self.rig.stim.stops == stops + 1 and self.rig.stim.output == 0.0, "e-stop zeroes at once"
        self.latched = True
        self.pending_zero_reason = "estop"
        self.stopping = False

    @rule()
    def release(self):
        try:
            self.rig.cmd("release_estop", user="dr-test")
        except StationRefused:
            return
        self.latched = False
        self.pending_zero_reason = None
        self.stale_ticks = 0

    @rule(cap=st.one_of(st.none(), st.floats(0, 120)))
    def clinician_cap(self, cap):
        self.rig.cmd("set_limits", clinician_cap=cap)
        self.cap = cap

    @rule(cap=st.one_of(st.none(), st.floats(1, 50)), force=st.floats(0, 60))
    def force(self, cap, force):
        self.rig.cmd("set_limits", force_cap_n=cap)
        self.force_cap = cap
        self.rig.sensor.force_n = force
        if cap is not None and force > cap:
            self.pending_zero_reason = "force cap"
        elif self.pending_zero_reason == "force cap":
            self.pending_zero_reason = None  # the cause went away before any tick saw it

    @rule(kind=st.sampled_from(["nan", "range", "stim_error", "sensor_error", "sensor_raises", "write_fails",
                                "late"]))
    def fault(self, kind):
        rig = self.rig
        armed = self.armed
        if kind == "nan":
            rig.sensor.force_n = math.nan
        elif kind == "range":
            rig.sensor.force_n = 1e4
        elif kind == "stim_error":
            rig.stim.error = "overcurrent (test)"
        elif kind == "sensor_error":
            rig.sensor.error = "checksum error on the serial line (test)"
        elif kind == "sensor_raises":
            rig.sensor.raise_next = True
        elif kind == "write_fails":
            rig.stim.fail_writes = True
        if not (kind in ("nan", "range") and rig.sensor.silent):  # a silent sensor delivers nothing
            self.pending_zero_reason = kind
        self._tick(lateness_s=0.05 if kind == "late" else 0.0)
        if armed and self.pending_zero_reason is None and self.latched:
            assert rig.stim.output == 0.0
            assert rig.station.procedure is None or rig.station.procedure.done
        # the cause goes away again (a release is still needed)
        rig.sensor.force_n = 0.0
        rig.stim.error = None
        rig.sensor.error = None
        rig.stim.fail_writes = False

    @rule()
    def sensor_silence(self):
        self.rig.sensor.silent = not self.rig.sensor.silent
        self.stale_ticks = 0

    @invariant()
    def never_above_the_device_range(self):
        if hasattr(self, "rig"):
            assert 0.0 <= self.rig.stim.output <= DEVICE_MAX


GateMachine.TestCase.settings = settings(max_examples=120, stateful_step_count=50, deadline=None,
                                         suppress_health_check=[HealthCheck.too_slow])
TestGateStateMachine = GateMachine.TestCase
