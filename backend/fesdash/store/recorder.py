"""The recorder sink: writes each trial's sample records to the store in chunks of at most 0.5 s.

``on_samples`` and ``on_event`` are called by the runtime's publisher and never block: they put the items
on a queue that a writer thread drains (the tick never waits for SQLite). Pending samples are written as
a chunk once they span 0.5 s of trial time, and at least every ``flush_interval_s`` of wall time, so a
server killed mid-trial loses at most the last half second. Events are written in order with the samples:
before a trial's ``procedure_finished`` / ``procedure_aborted`` / ``fault`` / ``estop`` event is handed to
``after_event``, every sample before it is on disk.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from fesdash.store.repositories import trials as trials_repo

log = logging.getLogger(__name__)

CHUNK_MAX_S = 0.5
_STOP = object()

#: ``after_event(db, event)``: the composition root's reaction to an event (finish the trial, start a fit);
#: called on the writer thread inside a transaction that the recorder commits.
AfterEvent = Callable[[Session, Mapping[str, Any]], None]


class Recorder:
    """The store's sample sink (``on_samples(batch)``, ``on_event(event)``, DESIGN.md section 2)."""

    def __init__(self, session_factory: sessionmaker[Session], *, after_event: AfterEvent | None = None,
                 chunk_max_s: float = CHUNK_MAX_S, flush_interval_s: float = 0.2) -> None:
        self._sessions = session_factory
        self._after_event = after_event
        self._chunk_max_s = chunk_max_s
        self._flush_interval_s = flush_interval_s
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._pending: dict[int, list[dict]] = {}
        self._pending_since: dict[int, float] = {}
        self._thread: threading.Thread | None = None
        self.chunks_written = 0
        self.samples_written = 0
        self.errors = 0

    # -- the sink interface (any thread; never blocks) -------------------------------------------------
    def on_samples(self, batch: list[Mapping[str, Any]]) -> None:
        self._queue.put(("samples", batch))

    def on_event(self, event: Mapping[str, Any]) -> None:
        self._queue.put(("event", event))

    # -- life cycle --------------------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="fesdash-recorder", daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Write everything pending and stop the writer."""
        if self._thread is not None:
            self._queue.put((_STOP, None))
            self._thread.join(timeout_s)
            self._thread = None

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until everything handed in so far is written (tests and the API's read-after-stop)."""
        done = threading.Event()
        self._queue.put(("sync", done))
        return done.wait(timeout_s)

    # -- the writer --------------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            try:
                kind, item = self._queue.get(timeout=self._flush_interval_s / 2)
            except queue.Empty:
                self._write(self._due_trials())
                continue
            if kind is _STOP:
                self._write(list(self._pending))
                return
            try:
                if kind == "samples":
                    self._take(item)
                    self._write(self._due_trials())
                elif kind == "event":
                    self._event(item)
                elif kind == "sync":
                    self._write(list(self._pending))
                    item.set()
            except Exception:  # a failed write must not kill the recorder; it is logged and counted
                self.errors += 1
                log.exception("recorder could not write")
                if kind == "sync":
                    item.set()

    def _take(self, batch: list[Mapping[str, Any]]) -> None:
        now = time.monotonic()
        for record in batch:
            trial_id = record.get("trial_id")
            if trial_id is None:
                continue  # idle samples between procedures are streamed, not kept
            pending = self._pending.setdefault(int(trial_id), [])
            if not pending:
                self._pending_since[int(trial_id)] = now
            pending.append(dict(record))

    def _due_trials(self) -> list[int]:
        now = time.monotonic()
        return [t for t, since in self._pending_since.items() if now - since >= self._flush_interval_s
                or self._span(self._pending[t]) >= self._chunk_max_s]

    @staticmethod
    def _span(records: list[dict]) -> float:
        return float(records[-1]["t_s"]) - float(records[0]["t_s"]) if records else 0.0

    def _split(self, records: list[dict]) -> list[list[dict]]:
        """Cut into chunks spanning less than ``chunk_max_s`` of trial time each."""
        chunks, current = [], []
        for record in records:
            if current and float(record["t_s"]) - float(current[0]["t_s"]) >= self._chunk_max_s - 1e-9:
                chunks.append(current)
                current = []
            current.append(record)
        if current:
            chunks.append(current)
        return chunks

    def _write(self, trial_ids: list[int]) -> None:
        """One transaction per trial, so that a trial the store does not know (deleted meanwhile) costs
        only its own samples."""
        for trial_id in trial_ids:
            records = self._pending.pop(trial_id, [])
            self._pending_since.pop(trial_id, None)
            if not records:
                continue
            chunks = self._split(records)
            try:
                with self._sessions() as db:
                    for chunk in chunks:
                        trials_repo.add_chunk(db, trial_id, chunk)
                    db.commit()
            except Exception:
                self.errors += 1
                log.exception("recorder could not write %d samples of trial %s", len(records), trial_id)
                continue
            self.chunks_written += len(chunks)
            self.samples_written += len(records)

    def _event(self, event: Mapping[str, Any]) -> None:
        trial_id = event.get("trial_id")
        if trial_id is not None:
            self._write([int(trial_id)] if int(trial_id) in self._pending else [])
        with self._sessions() as db:
            if trial_id is not None and trials_repo.get_trial(db, int(trial_id)) is not None:
                data = {k: v for k, v in event.items()
                        if k not in ("kind", "session_id", "trial_id", "t_s", "reason", "result")}
                trials_repo.add_event(db, int(trial_id), str(event.get("kind")), _float(event.get("t_s")),
                                      event.get("reason"), _jsonable(data))
            if self._after_event is not None:
                self._after_event(db, event)
            db.commit()


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def _jsonable(value: Any) -> Any:
    """Events may carry numpy scalars or tuples; the JSON column wants plain types."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and value != value:
        return None
    return value
