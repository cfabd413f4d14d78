"""What runs in the web process's worker pool (never in the control process, DESIGN.md section 2):
identification fits, tuning and offline simulations. Top-level functions of plain arguments, so that they
pickle into a spawned worker; they return plain JSON-able dicts.

Also how those workers die with the web process (docs/safety.md, "No process left behind"):
``worker_context()`` is the pool's multiprocessing context and ``die_with_parent`` runs in each worker's
initializer."""

from __future__ import annotations

import ctypes
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from multiprocessing.context import BaseContext, SpawnContext, SpawnProcess
from typing import Any

import numpy as np

#: ``prctl`` option (linux/prctl.h): the signal the kernel sends this process when its parent dies.
PR_SET_PDEATHSIG = 1
#: Where the parent-death signal cannot be armed (not Linux): how often a worker looks at its parent.
PARENT_POLL_S = 0.2


def die_with_parent(parent_pid: int) -> None:
    """Make this pool worker die with the web process ``parent_pid``, also when that is killed with
    SIGKILL (no ``atexit``, no pool shutdown then). A worker blocked on its call queue would never
    notice by itself: it holds both ends of that pipe, so it never reads end-of-file.

    On Linux the kernel sends SIGKILL the moment the parent goes (``PR_SET_PDEATHSIG``): nothing to run
    in the worker, so not delayed by a fit holding the GIL. The parent may already be gone by the time
    the signal is armed (nobody would send it then): hence the check of ``getppid()`` right after.
    Elsewhere a daemon thread polls ``getppid()``."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(0)
    if not armed:
        threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), name="fesdash-parent-watch",
                         daemon=True).start()


def _exit_when_orphaned(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(0)


class _Keeper:
    """One daemon thread of the web process that starts every pool worker.

    Linux sends the parent-death signal when the *thread* that forked the child ends, not the process.
    ``ProcessPoolExecutor`` forks a worker in whichever thread calls ``submit``: a request thread (anyio
    retires idle ones after 10 s) or the station client's delivery thread (gone when the control process
    is restarted). A worker forked there would be killed while the web process lives, and the pool
    broken (``BrokenProcessPool``). This thread ends only with the process."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[Callable[[], Any], Future]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def call(self, fn: Callable[[], Any]) -> Any:
        if threading.current_thread() is self._thread:
            return fn()
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="fesdash-pool-keeper", daemon=True)
                self._thread.start()
        done: Future = Future()
        self._jobs.put((fn, done))
        return done.result()

    def _run(self) -> None:
        while True:
            fn, done = self._jobs.get()
            try:
                done.set_result(fn())
            except BaseException as exc:  # handed to the caller, who raises it
                done.set_exception(exc)


_keeper = _Keeper()


class _KeeperSpawnProcess(SpawnProcess):
    """A spawned process forked by the keeper thread (see ``_Keeper``)."""

    @staticmethod
    def _Popen(process_obj: Any) -> Any:  # noqa: N802 - multiprocessing's hook name
        return _keeper.call(lambda: SpawnProcess._Popen(process_obj))


class _KeeperSpawnContext(SpawnContext):
    Process = _KeeperSpawnProcess


def worker_context() -> BaseContext:
    """The pool's multiprocessing context: spawn (no fork of a threaded web process), its workers forked
    by a thread that lives as long as the web process (see ``_Keeper``)."""
    return _KeeperSpawnContext()


def fit_identification(mode: str, u: list[float] | np.ndarray, force_n: list[float] | np.ndarray,
                       period_s: float, previous_model: dict | None = None,
                       alignment: str = "start") -> dict[str, Any]:
    """Fit the Hammerstein model (``full``) or re-fit the IRC only (``irc``, keeping the previous LAD and
    tau); returns ``{"model": model JSON, "identification": the session-sim identification object}``.

    ``alignment="start"``: the station's records pair the force read at the start of a tick with the
    stimulation written at that tick (see ``science.identification.identify``)."""
    from fesdash.science.identification import identify, identify_irc
    from fesdash.science.model import HammersteinModel

    u_arr = np.asarray(u, dtype=float)
    f_arr = np.asarray(force_n, dtype=float)
    if mode == "irc":
        if previous_model is None:
            raise ValueError("the quick (irc) identification needs a previous model of this participant")
        prev = HammersteinModel.from_json(previous_model)
        result = identify_irc(u_arr, f_arr, period_s, prev.lad, prev.tau_s, alignment=alignment)
    else:
        result = identify(u_arr, f_arr, period_s, alignment=alignment)
    return {"model": result.model.to_json(), "identification": result.to_json()}


def tune_parameters(controller: str, model: dict, period_s: float, tolerated_max: float | None = None,
                    slew_per_s: float | None = None) -> dict[str, Any]:
    """The station's design procedure for ``controller`` on ``model`` (the robust tuner; the published
    values for ``hybrid-adrc-paper``), within the session's tolerated maximum when there is one and
    through the safety gate's slew limit on rises (``slew_per_s``) when a session is open."""
    from fesdash.science.controllers import make_controller
    from fesdash.science.model import HammersteinModel
    from fesdash.science.tuning import design_parameters

    params = design_parameters(controller, HammersteinModel.from_json(model), period_s,
                               tolerated_max=tolerated_max, slew_per_s=slew_per_s)
    return dict(make_controller(controller, period_s, params).parameters)


def simulate(model: dict, controller: str, parameters: dict | None, reference: dict, duration_s: float,
             period_s: float, seed: int, designed: dict | None = None,
             slew_per_s: float | None = None) -> dict[str, Any]:
    """The tuning preview: the identified model run as a noiseless virtual participant under the chosen
    controller (``designed`` parameters, or designed here) and reference (``simulate_trial``), through
    the station's slew limit on rises when a session is open (``slew_per_s``)."""
    from fesdash.science.closed_loop import simulate_trial
    from fesdash.science.controllers import make_controller
    from fesdash.science.model import HammersteinModel
    from fesdash.science.participant import ParticipantSpec
    from fesdash.science.references import reference_from_json

    hm = HammersteinModel.from_json(model)
    ref = reference_from_json(reference)
    base = designed if designed is not None else tune_parameters(controller, model, period_s,
                                                                  slew_per_s=slew_per_s)
    ctl = make_controller(controller, period_s, {**base, **(parameters or {})})
    spec = ParticipantSpec.from_json({**model, "tolerated_max": hm.irc.t_max})
    run = simulate_trial(ctl, ref, spec, duration_s, period_s, seed, slew_per_s=slew_per_s)
    return {"controller": {"name": controller, "parameters": dict(ctl.parameters)},
            "reference": ref.to_json(),
            "duration_s": duration_s, "period_s": period_s, "metrics": run.metrics.to_json(),
            "t_s": run.t_s.tolist(), "reference_n": run.reference_n.tolist(), "force_n": run.force_n.tolist(),
            "command": run.command.tolist(), "stimulation": run.stimulation.tolist(),
            "z1": np.nan_to_num(run.z1, nan=0.0).tolist()}
