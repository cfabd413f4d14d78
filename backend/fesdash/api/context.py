"""The composition root's state: store, recorder, live hub, station client, worker pool, auth state.

``AppContext.start()`` runs in the app's lifespan: it refuses an unmigrated database, recovers what a dead
server left (trials ``running`` -> ``interrupted`` with their samples, sessions closed), prints the one-time
setup link when there is no user, and starts the recorder, the worker pool and the station's control
process with the recorder and the hub as its sinks. ``stop()`` shuts the station down first (stimulation to
zero), then drains the recorder.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from fesdash.api.auth import tokens
from fesdash.api.auth.ratelimit import LoginRateLimiter
from fesdash.api.hub import LiveHub
from fesdash.config import Settings
from fesdash.store.engine import check_migrated, make_engine, make_session_factory
from fesdash.store.recorder import Recorder
from fesdash.store.repositories import audit
from fesdash.store.repositories import sessions as sessions_repo
from fesdash.store.repositories import trials as trials_repo
from fesdash.store.repositories import users as users_repo

log = logging.getLogger("fesdash.api")

INTERRUPTED_REASON = "the server stopped while the trial was running; samples up to then are kept"
#: Numeric libraries in the web process (and its workers) keep to one thread each, so that the control
#: process keeps its core (DESIGN.md section 2).
SINGLE_THREAD_ENV = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}

#: ``station_factory(settings, sinks) -> station client`` (already started or with ``start()``).
StationFactory = Callable[[Settings, list[Any]], Any]


def limit_numeric_threads() -> None:
    for name, value in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(name, value)


def _worker_init(parent_pid: int | None = None) -> None:
    """A pool worker's start: one numeric thread, and death with the web process ``parent_pid`` even
    on its ``kill -9`` (``workers.die_with_parent``, docs/safety.md "No process left behind")."""
    limit_numeric_threads()
    if parent_pid is not None:
        from fesdash.api.workers import die_with_parent

        die_with_parent(parent_pid)


class AppContext:
    def __init__(self, settings: Settings, station_factory: StationFactory | None = None,
                 print_setup_link: Callable[[str], None] | None = None) -> None:
        self.settings = settings
        self.engine = make_engine(settings.database_url)
        self.session_factory = make_session_factory(self.engine)
        self.hub = LiveHub()
        self.limiter = LoginRateLimiter(settings.login_max_failures, settings.login_window_s,
                                        settings.login_account_max_failures, settings.login_account_window_s)
        self.station: Any = None
        self.station_error: str | None = None
        self._station_factory = station_factory
        self._print_setup_link = print_setup_link or (lambda text: print(text, file=sys.stderr, flush=True))
        self._setup_digest: str | None = None
        self._pool: ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
        self._designs: dict[tuple, Future] = {}
        self._starts = 0
        self.station_lock = threading.RLock()  # one procedure start at a time (DB row + station command)
        from fesdash.api.station_events import StationEvents

        self.events = StationEvents(self)
        self.recorder = Recorder(self.session_factory, after_event=self.events.after_event)

    # -- life cycle -------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start once; a nested lifespan (a second test client on the same app) only counts."""
        with self._pool_lock:
            self._starts += 1
            if self._starts > 1:
                return
        check_migrated(self.engine)
        with self.session_factory() as db:
            interrupted = trials_repo.mark_interrupted(db, INTERRUPTED_REASON)
            closed = sessions_repo.close_open_sessions(db)
            if interrupted:
                audit.record(db, "trials_interrupted", details={"trial_ids": interrupted})
            db.commit()
            needs_setup = users_repo.count_users(db) == 0
        if interrupted or closed:
            log.warning("recovered after an unclean stop: %d trial(s) interrupted, %d session(s) closed",
                        len(interrupted), closed)
        if needs_setup:
            secret = tokens.new_secret()
            self._setup_digest = tokens.digest(secret)
            s = self.settings
            self._print_setup_link(f"fesdash: no user exists yet. Create the first administrator at "
                                   f"http://{s.host}:{s.port}/#/setup?token={secret} (one-time link)")
        self.recorder.start()
        if self._station_factory is not None:
            try:
                self.station = self._station_factory(self.settings, [self.recorder, self.hub])
            except Exception as exc:  # the dashboard still serves history; procedures are refused
                self.station_error = f"the control process could not start: {exc}"
                log.exception("station failed to start")

    def stop(self) -> None:
        with self._pool_lock:
            self._starts -= 1
            if self._starts > 0:
                return
        station, self.station = self.station, None
        if station is not None:
            try:
                station.shutdown()  # stimulation to zero, control process joined
            except Exception:
                log.exception("station shutdown failed")
        self.recorder.stop()
        with self._pool_lock:
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
        self.engine.dispose()

    # -- first-run setup --------------------------------------------------------------------------------
    def setup_open(self) -> bool:
        return self._setup_digest is not None

    def check_setup_token(self, secret: str) -> bool:
        return self._setup_digest is not None and tokens.same(tokens.digest(secret), self._setup_digest)

    def close_setup(self) -> None:
        self._setup_digest = None

    # -- controller designs, cached per (model, controller, ceiling) ---------------------------------------
    def design(self, model_id: int, model: dict, controller: str, tolerated_max: float | None) -> Future:
        """The station's design of ``controller`` for a stored model, computed once in the worker pool (the
        robust tuner takes seconds) and shared by the tuning preview and the tracking trials. It is
        designed for the open session's safety gate (its slew limit on rises), which clips what the
        controller asks for before it reaches the participant."""
        from fesdash.api.workers import tune_parameters

        slew = self.gate_slew_per_s()
        key = (model_id, controller, tolerated_max, slew)
        with self._pool_lock:
            future = self._designs.get(key)
            if future is not None and not (future.done() and future.exception() is not None):
                return future
        future = self.pool.submit(tune_parameters, controller, model, self.settings.control_period_s,
                                  tolerated_max, slew)
        with self._pool_lock:
            self._designs[key] = future
        return future

    def gate_slew_per_s(self) -> float | None:
        """The open session's slew limit (stimulation units per second), None without a session."""
        if self.station is None:
            return None
        slew = (self.station.status().get("limits") or {}).get("slew_per_s")
        return float(slew) if slew is not None else None

    # -- worker pool for fits and tuning ----------------------------------------------------------------
    @property
    def pool(self) -> ProcessPoolExecutor:
        with self._pool_lock:
            if self._pool is None:
                from fesdash.api.workers import worker_context

                # Spawned from a thread that lives as long as this process, and told this pid: the
                # workers die with it (docs/safety.md, "No process left behind").
                self._pool = ProcessPoolExecutor(self.settings.fit_workers, mp_context=worker_context(),
                                                 initializer=_worker_init, initargs=(os.getpid(),))
            return self._pool
