"""The sample bus: every tick's record, in batches, to the sinks the runtime was handed (DESIGN.md s. 2).

The tick only appends to the open batch (a list append) and, every ``batch_s`` of station time, moves
it onto a bounded queue; a delivery thread takes batches and events off that queue and calls each sink's
``on_samples(batch)`` / ``on_event(event)``. So a slow or failing sink never blocks the tick: when the
queue is full the oldest sample batch is dropped and counted (events are never dropped). Events and
samples keep their order: an event first closes the open batch, so a sink sees the samples up to a fault
before the fault.

``lossless=True`` (virtual time at speed 0 only, where there is no deadline to miss) makes a full queue
wait for the sinks instead of dropping, so that a test or a simulated session keeps every sample.
``deliver="inline"`` calls the sinks from the tick itself: for tests that drive a station by hand.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Iterable
from typing import Protocol

log = logging.getLogger(__name__)

DEFAULT_BATCH_S = 0.04
DEFAULT_MAX_PENDING = 256


class Sink(Protocol):
    def on_samples(self, batch: list[dict]) -> None: ...

    def on_event(self, event: dict) -> None: ...


class SampleBus:
    """Batching, bounded, non-blocking fan-out of sample records and events to sinks."""

    def __init__(self, sinks: Iterable[Sink] = (), batch_s: float = DEFAULT_BATCH_S,
                 max_pending: int = DEFAULT_MAX_PENDING, lossless: bool = False,
                 deliver: str = "thread") -> None:
        if deliver not in ("thread", "inline"):
            raise ValueError(f"deliver must be 'thread' or 'inline', not {deliver!r}")
        self.sinks = list(sinks)
        self.batch_s = float(batch_s)
        self.max_pending = int(max_pending)
        self.lossless = bool(lossless)
        self.inline = deliver == "inline"
        self.seq = 0
        self.dropped_batches = 0
        self.dropped_samples = 0
        self.sink_errors = 0
        self._batch: list[dict] = []
        self._batch_start_s: float | None = None
        self._queue: deque[tuple[str, object]] = deque()
        self._pending_batches = 0
        self._cond = threading.Condition()
        self._closed = False
        self._busy = False
        self._thread: threading.Thread | None = None
        if not self.inline:
            self._thread = threading.Thread(target=self._deliver_forever, name="fesdash-bus", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------------------ the tick's side
    def publish(self, record: dict, t_s: float) -> None:
        """Add one tick's record (its ``seq`` is set here); hand the batch on when it is ``batch_s`` old."""
        record["seq"] = self.seq
        self.seq += 1
        if self._batch_start_s is None:
            self._batch_start_s = t_s
        self._batch.append(record)
        if t_s - self._batch_start_s >= self.batch_s - 1e-12:
            self.flush_batch()

    def event(self, event: dict) -> None:
        """Hand on an event, after the samples that came before it."""
        self.flush_batch()
        self._put("event", event)

    def flush_batch(self) -> None:
        if self._batch:
            batch, self._batch, self._batch_start_s = self._batch, [], None
            self._put("samples", batch)

    def status(self, status: dict) -> None:
        """Hand on a status snapshot (to sinks that have ``on_status``); not ordered with the samples."""
        self._put("status", status)

    def _put(self, kind: str, item: object) -> None:
        if self.inline:
            self._call(kind, item)
            return
        with self._cond:
            if kind == "samples":
                if self._pending_batches >= self.max_pending:
                    if self.lossless:
                        while self._pending_batches >= self.max_pending and not self._closed:
                            self._cond.wait(0.1)
                    else:
                        self._drop_oldest_batch()
                self._pending_batches += 1
            self._queue.append((kind, item))
            self._cond.notify_all()

    def _drop_oldest_batch(self) -> None:
        for i, (kind, item) in enumerate(self._queue):
            if kind == "samples":
                del self._queue[i]
                self._pending_batches -= 1
                self.dropped_batches += 1
                self.dropped_samples += len(item)  # type: ignore[arg-type]
                return

    # -------------------------------------------------------------------------- the delivery side
    def _deliver_forever(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if not self._queue and self._closed:
                    return
                kind, item = self._queue.popleft()
                if kind == "samples":
                    self._pending_batches -= 1
                self._busy = True
                self._cond.notify_all()
            self._call(kind, item)
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def _call(self, kind: str, item: object) -> None:
        for sink in self.sinks:
            try:
                if kind == "samples":
                    sink.on_samples(item)  # type: ignore[arg-type]
                elif kind == "event":
                    sink.on_event(item)  # type: ignore[arg-type]
                elif hasattr(sink, "on_status"):
                    sink.on_status(item)  # type: ignore[attr-defined]
            except Exception:
                self.sink_errors += 1
                log.exception("a sink failed; the tick goes on")

    def drain(self, timeout_s: float = 5.0) -> bool:
        """Flush the open batch and wait until the sinks have everything (not from the tick!)."""
        self.flush_batch()
        if self.inline:
            return True
        with self._cond:
            return self._cond.wait_for(lambda: not self._queue and not self._busy, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        self.drain(timeout_s)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def stats(self) -> dict:
        dropped = self.dropped_batches + sum(getattr(s, "dropped_batches", 0) for s in self.sinks)
        return {"seq": self.seq, "dropped_batches": dropped,
                "dropped_samples": self.dropped_samples, "sink_errors": self.sink_errors,
                "pending_batches": self._pending_batches}
