"""The deadline loop's timing: pacers (real deadlines or virtual time) and lateness statistics.

DESIGN.md section 2: absolute deadlines ``t0 + k h`` on ``time.perf_counter`` (sleep until shortly before
the deadline, then wait precisely), so that lateness never accumulates; a tick that starts more than one
period late has missed a deadline (an *overrun*), and the loop skips to the next deadline in the future
rather than bursting to catch up. While it waits, the loop hands the time to an ``io(timeout_s)`` callable
(the control process waits on its command and e-stop pipes there), so that a command is taken between
ticks and an e-stop the moment it arrives.

With virtual devices the loop can run on virtual time at any speed: ``speed`` 1 is real time, 2 twice as
fast, and 0 as fast as the CPU allows (tests, ``session-sim``). The tick time handed to the station is
always ``k h``: exactly the deadline, on virtual and real time alike.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable

#: Histogram resolution: log-spaced bins, this many per decade, from 1 us to 100 s.
_BINS_PER_DECADE = 50
_FLOOR_S = 1e-6
_N_BINS = 8 * _BINS_PER_DECADE + 1
#: How long before a deadline the loop stops sleeping and waits precisely (busy-waits).
DEFAULT_SPIN_S = 0.0003


class LatenessStats:
    """Streaming lateness statistics: a log-spaced histogram (about 5 % resolution), exact max and mean,
    and the overrun count. Percentiles are the upper edge of the bin that holds them (conservative)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.counts = [0] * _N_BINS
        self.ticks = 0
        self.overruns = 0
        self.max_s = 0.0
        self.sum_s = 0.0

    def record(self, lateness_s: float, overrun: bool = False) -> None:
        self.ticks += 1
        self.sum_s += lateness_s
        if lateness_s > self.max_s:
            self.max_s = lateness_s
        if overrun:
            self.overruns += 1
        if lateness_s <= _FLOOR_S:
            self.counts[0] += 1
        else:
            i = int(_BINS_PER_DECADE * math.log10(lateness_s / _FLOOR_S)) + 1
            self.counts[min(i, _N_BINS - 1)] += 1

    def percentile_s(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of lateness, seconds (0 with no ticks)."""
        return self.percentiles_s((q,))[0]

    def percentiles_s(self, qs: tuple[float, ...]) -> list[float]:
        """Several percentiles (ascending ``qs``) in one pass over the histogram."""
        if self.ticks == 0:
            return [0.0 for _ in qs]
        out = []
        ranks = [q / 100.0 * self.ticks for q in qs]
        j = 0
        seen = 0
        for i, c in enumerate(self.counts):
            if not c:
                continue
            seen += c
            while j < len(ranks) and seen >= ranks[j]:
                edge = 0.0 if i == 0 else _FLOOR_S * 10 ** (i / _BINS_PER_DECADE)
                out.append(min(edge, self.max_s))
                j += 1
            if j == len(ranks):
                return out
        return out + [self.max_s] * (len(ranks) - j)

    def to_json(self) -> dict:
        p50, p99 = self.percentiles_s((50, 99))
        return {"ticks": self.ticks, "overruns": self.overruns,
                "lateness_ms": {"p50": round(p50 * 1e3, 4),
                                "p99": round(p99 * 1e3, 4),
                                "max": round(self.max_s * 1e3, 4),
                                "mean": round(self.sum_s / self.ticks * 1e3, 4) if self.ticks else 0.0}}


class DeadlinePacer:
    """Real deadlines ``t0 + k h / speed`` on ``time.perf_counter``. ``wait(io)`` returns at the next
    deadline with ``(k, lateness_s, overrun)``, having given the waiting time to ``io(timeout_s)``."""

    def __init__(self, period_s: float, speed: float = 1.0, spin_s: float = DEFAULT_SPIN_S) -> None:
        if not (period_s > 0 and speed > 0):
            raise ValueError("a deadline pacer needs period_s > 0 and speed > 0")
        self.period_s = float(period_s)
        self.wall_period_s = self.period_s / float(speed)
        self.spin_s = float(spin_s)
        self.k = -1
        self.t0 = 0.0

    def start(self) -> None:
        self.t0 = time.perf_counter()
        self.k = -1

    def wait(self, io: Callable[[float], None]) -> tuple[int, float, bool]:
        perf = time.perf_counter
        self.k += 1
        while True:
            deadline = self.t0 + self.k * self.wall_period_s   # anew each time: ``io`` may resync
            remaining = deadline - perf()
            if remaining <= self.spin_s:
                break
            io(remaining - self.spin_s)
        while perf() < deadline:
            pass
        lateness = perf() - deadline
        overrun = lateness > self.wall_period_s
        if overrun:
            # Skip the deadlines already missed: the next one is in the future.
            self.k = int((perf() - self.t0) / self.wall_period_s)
        return self.k, lateness, overrun

    def resync(self) -> None:
        """Start the deadlines afresh from now (after a long, deliberate pause such as opening devices);
        keeps ``k`` increasing so that the tick time never goes back."""
        self.t0 = time.perf_counter() - (self.k + 1) * self.wall_period_s


class VirtualPacer:
    """Speed 0: no waiting at all; every tick is exactly on its (virtual) deadline. ``io(0)`` is still
    called between ticks so that commands and e-stops are taken."""

    def __init__(self, period_s: float) -> None:
        self.period_s = float(period_s)
        self.k = -1

    def start(self) -> None:
        self.k = -1

    def wait(self, io: Callable[[float], None]) -> tuple[int, float, bool]:
        io(0.0)
        self.k += 1
        return self.k, 0.0, False

    def resync(self) -> None:
        pass


def make_pacer(period_s: float, speed: float) -> DeadlinePacer | VirtualPacer:
    return VirtualPacer(period_s) if speed == 0 else DeadlinePacer(period_s, speed)


#: ``mlockall`` flags (Linux): what is mapped now, what will be mapped, each page when first touched
#: (so that the call does not fault in the whole address space: 360 MB mapped, 120 MB resident here).
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
#: The loop's real-time priority (SCHED_FIFO); the emulators run at 5 and the kernel's tty work at 1
#: (``devices.serial_port.TTY_WORK``), below it.
LOOP_PRIORITY = 10


def tune_for_realtime(core: int | None = None) -> dict:
    """Best effort, in the control process: pin to one core, ask for a real-time or high priority,
    and cut the kernel's timer slack so that short sleeps end on time. Returns what was achieved.

    Before the priority is raised (at normal priority, so that it holds up nobody):
    - a full garbage collection, and ``gc.freeze()``: everything imported so far goes to the permanent
      generation, so that no later collection walks it. A full collection of the control process (scipy
      imported) takes about 100 ms; at real-time priority on the pinned core that is 100 ms in which
      nothing else of that priority runs there (measured: a control process starting on the shared
      machine held up another station's loop for 35 ms, which faulted as "ran 35.5 ms late");
    - ``mlockall``, so that the loop's pages stay in memory (no page fault that waits for the disk while a
      browser takes memory). Only where the lock cannot fail later (CAP_IPC_LOCK, or no lock limit): with
      a finite limit, ``MCL_FUTURE`` would make a later allocation fail instead.

    And at exit (``atexit``: the control process is spawned, so its interpreter exits normally) the process
    goes back to normal scheduling first: the interpreter's teardown and the kernel's freeing of its memory
    took 30 to 36 ms of CPU without a pause, which at real-time priority on the pinned core is a late tick
    for any other loop there (measured: a test's control process exiting faulted a station on the same
    machine, "ran 30.3 ms late").
    """
    import gc

    achieved: dict = {"pinned": None, "scheduler": "default", "timer_slack_ns": None}
    gc.collect()
    gc.freeze()
    achieved["gc_frozen"] = gc.get_freeze_count()
    achieved["mlockall"] = _lock_memory()
    if hasattr(os, "sched_setaffinity"):
        try:
            cpus = sorted(os.sched_getaffinity(0))
            target = cpus[-1] if core is None else core
            os.sched_setaffinity(0, {target})
            achieved["pinned"] = target
        except OSError:
            pass
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(LOOP_PRIORITY))
            achieved["scheduler"] = "SCHED_FIFO"
            _leave_realtime_at_exit()
        except (OSError, AttributeError):
            try:
                os.nice(-5)
                achieved["scheduler"] = "nice -5"
            except OSError:
                pass
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_TIMERSLACK = 29
            if libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
                achieved["timer_slack_ns"] = 1
        except (OSError, AttributeError):
            pass
    # The kernel's tty work (received serial bytes) at real-time priority while a serial port is open: a
    # live dict, filled in when the devices open (devices.serial_port).
    from fesdash.devices.serial_port import tty_work_report
    achieved["tty_flip_work"] = tty_work_report()
    return achieved


CAP_IPC_LOCK = 14
_LEAVING_REGISTERED = False


def _leave_realtime_at_exit() -> None:
    global _LEAVING_REGISTERED
    if _LEAVING_REGISTERED:
        return
    _LEAVING_REGISTERED = True
    import atexit
    atexit.register(leave_realtime)


def leave_realtime() -> None:
    """Back to normal scheduling (before exiting: nothing of the teardown needs the core)."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _has_capability(bit: int) -> bool:
    """Whether this process holds a Linux capability (its effective set, /proc/self/status)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> bit & 1)
    except (OSError, ValueError, IndexError):
        pass
    return False


def _lock_memory() -> str:
    """``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)`` where it cannot fail later; what happened."""
    if not sys.platform.startswith("linux"):
        return "not on this platform"
    try:
        import ctypes
        import resource
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        if soft != resource.RLIM_INFINITY and not _has_capability(CAP_IPC_LOCK):
            return f"skipped (lock limit {soft} bytes and no CAP_IPC_LOCK)"
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
            return "locked (current and future pages, on first touch)"
        return f"failed ({os.strerror(ctypes.get_errno())})"
    except (OSError, AttributeError, ValueError) as exc:
        return f"failed ({exc})"
