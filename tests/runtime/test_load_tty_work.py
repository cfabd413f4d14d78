"""What takes the time off the tick's path (issue 11, finding 9), checked where it can be checked:

- the kernel's tty flip-buffer work (``kworker/u*``) runs at SCHED_FIFO 1 while a serial port is open, new
  workers are raised as they appear, and everything goes back when the last port closes
  (``devices.serial_port.TTY_WORK``); on a fake /proc, and on this machine where the privilege is there;
- the control process collects and freezes its garbage and locks its memory *before* it takes real-time
  priority, and leaves it before its exit (``runtime.loop.tune_for_realtime``), in a process of its own.

No timing is asserted: the effect on the figures is ``fesdash bench loop --load`` (docs/benchmarks.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fesdash.devices.emulators.pty import PseudoTerminal
from fesdash.devices.serial_port import TTY_WORK, TtyWorkPriority, close_port, open_serial

OTHER = 0


class FakeKernel:
    """kthreadd's children in a fake /proc, and the scheduling calls on them."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.policy: dict[int, int] = {}
        self.nice: dict[int, int] = {}
        self.calls: list[tuple] = []
        self.refuse = False
        self.now = 0.0

    def threads(self, names: dict[int, str]) -> None:
        (self.root / "2" / "task" / "2").mkdir(parents=True, exist_ok=True)
        (self.root / "2" / "task" / "2" / "children").write_text(" ".join(map(str, names)) + " ")
        for pid, name in names.items():
            (self.root / str(pid)).mkdir(exist_ok=True)
            (self.root / str(pid) / "comm").write_text(name + "\n")
            self.policy.setdefault(pid, OTHER)
            self.nice.setdefault(pid, 0)

    def getscheduler(self, pid: int) -> int:
        return self.policy[pid]

    def setscheduler(self, pid: int, policy: int, param) -> None:
        if self.refuse:
            raise PermissionError(1, "Operation not permitted")
        self.calls.append((pid, policy, param.sched_priority))
        self.policy[pid] = policy

    def getnice(self, pid: int) -> int:
        return self.nice[pid]

    def setnice(self, pid: int, nice: int) -> None:
        self.nice[pid] = nice

    def work(self, **kw) -> TtyWorkPriority:
        return TtyWorkPriority(self.root, getscheduler=self.getscheduler, setscheduler=self.setscheduler,
                               getnice=self.getnice, setnice=self.setnice, clock=lambda: self.now, **kw)


@pytest.fixture
def kernel(tmp_path) -> FakeKernel:
    k = FakeKernel(tmp_path)
    k.threads({10: "kworker/u8:0-events_unbound", 11: "kworker/0:1-events", 12: "kworker/u8:1",
               13: "ksoftirqd/0", 14: "kworker/R-rcu_gp"})
    return k


def test_only_the_unbound_workers_are_raised_while_a_port_is_open(kernel):
    work = kernel.work(check_s=2.0)
    port = object()
    work.acquire(port)
    assert {pid for pid, policy in kernel.policy.items() if policy == os.SCHED_FIFO} == {10, 12}
    assert all(prio == 1 for _, _, prio in kernel.calls)
    assert work.report["state"] == "raised" and work.report["priority"] == "SCHED_FIFO 1"
    assert work.report["threads"] == 2 and work.report["raised"] == 2
    work.release(port)
    assert all(policy == OTHER for policy in kernel.policy.values())
    assert work.report["state"].startswith("restored")


def test_workers_the_kernel_starts_later_are_raised_at_the_next_check(kernel):
    work = kernel.work(check_s=2.0)
    work.acquire(object())
    kernel.threads({10: "kworker/u8:0", 12: "kworker/u8:1", 15: "kworker/u8:2"})   # 11, 13, 14 gone
    work.maintain()
    assert kernel.policy[15] == OTHER            # not before the next check: the reads stay cheap
    kernel.now += 2.0
    work.maintain()
    assert kernel.policy[15] == os.SCHED_FIFO and work.report["raised"] == 3


def test_one_port_of_several_closing_keeps_them_raised(kernel):
    work = kernel.work()
    a, b = object(), object()
    work.acquire(a)
    work.acquire(b)
    work.release(a)
    assert kernel.policy[10] == os.SCHED_FIFO
    work.release(a)                              # twice is harmless
    assert kernel.policy[10] == os.SCHED_FIFO
    work.release(b)
    assert kernel.policy[10] == OTHER


def test_workers_already_real_time_are_left_as_they_are(kernel):
    kernel.policy[12] = os.SCHED_FIFO            # raised by an administrator (or another station)
    work = kernel.work()
    port = object()
    work.acquire(port)
    work.release(port)
    assert kernel.policy[12] == os.SCHED_FIFO and kernel.policy[10] == OTHER


def test_without_the_privilege_the_station_says_so_and_carries_on(kernel):
    kernel.refuse = True
    work = kernel.work()
    work.acquire(object())
    assert work.report["state"] == "not permitted" and "not permitted" in work.report["error"]


def test_a_kernel_without_the_child_list_is_reported(tmp_path):
    work = TtyWorkPriority(tmp_path)
    work.acquire(object())
    assert work.report["state"] == "unavailable"


def _may_raise_kworkers() -> bool:
    children = Path("/proc/2/task/2/children")
    if not children.exists():
        return False
    return os.geteuid() == 0


@pytest.mark.skipif(not _may_raise_kworkers(), reason="needs Linux, /proc/2/task/2/children and root")
def test_opening_a_serial_port_raises_this_machines_tty_workers_and_closing_restores_them():
    pty = PseudoTerminal()
    port = open_serial(pty.path, baudrate=115200, what="force sensor")
    try:
        assert TTY_WORK.report["state"] == "raised", TTY_WORK.report
        workers = TTY_WORK._workers()
        assert workers
        assert all(os.sched_getscheduler(pid) == os.SCHED_FIFO for pid in workers if _alive(pid))
        raised = dict(TTY_WORK._raised)
    finally:
        close_port(port)
        pty.close()
    assert TTY_WORK.report["state"].startswith("restored")
    # the ones this process raised are back at normal priority (another station may hold its own)
    assert all(os.sched_getscheduler(pid) == os.SCHED_OTHER for pid in raised if _alive(pid))


def _alive(pid: int) -> bool:
    return Path(f"/proc/{pid}").exists()


def test_the_control_process_freezes_its_garbage_and_locks_its_memory_before_real_time_and_leaves_it():
    """In a process of its own (it pins and raises the calling process): what tune_for_realtime did, and
    that the process is back at normal scheduling for its exit."""
    code = ("import atexit, json, os\n"
            "import fesdash.science.identification\n"
            "from fesdash.runtime.loop import tune_for_realtime\n"
            # registered first, so it runs last: the policy the interpreter's teardown runs at
            "atexit.register(lambda: print('exit policy', os.sched_getscheduler(0)))\n"
            "r = tune_for_realtime()\n"
            "status = open('/proc/self/status').read()\n"
            "r['VmLck_kB'] = int(status.split('VmLck:')[1].split()[0])\n"
            "r['policy'] = os.sched_getscheduler(0)\n"
            "print(json.dumps(r, default=str))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         check=True)
    lines = out.stdout.strip().splitlines()
    r = json.loads(lines[-2])
    assert r["gc_frozen"] > 10_000                  # scipy and the rest are in the permanent generation
    if r["scheduler"] == "SCHED_FIFO":
        assert r["policy"] == os.SCHED_FIFO
        assert lines[-1] == f"exit policy {os.SCHED_OTHER}"   # it leaves real time before its teardown
    assert "state" in r["tty_flip_work"]
    if r["mlockall"].startswith("locked"):
        assert r["VmLck_kB"] > 0
    else:
        assert r["mlockall"].startswith(("skipped", "failed", "not on"))
