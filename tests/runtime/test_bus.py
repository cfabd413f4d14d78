"""The sample bus: batches by station time, events after the samples before them, never blocking the
tick on a slow sink (drop-oldest, counted), lossless only when asked (speed 0)."""

from __future__ import annotations

import threading

from fesdash.runtime.bus import SampleBus
from tests.runtime.doubles import ListSink


def test_batches_cover_about_40_ms_and_carry_sequence_numbers():
    sink = ListSink()
    batches = []
    sink.on_samples = lambda b: (batches.append(len(b)), sink.samples.extend(b))
    bus = SampleBus([sink], batch_s=0.04, deliver="inline")
    for k in range(100):
        bus.publish({"k": k}, k * 0.01)
    assert batches == [5] * 20                        # t = 0, .01, .., .04 -> one batch
    assert [r["seq"] for r in sink.samples] == list(range(100))


def test_an_event_flushes_the_samples_before_it():
    order = []

    class Sink:
        def on_samples(self, b):
            order.extend(("s", r["k"]) for r in b)

        def on_event(self, e):
            order.append(("e", e["kind"]))

    bus = SampleBus([Sink()], deliver="thread")
    for k in range(3):
        bus.publish({"k": k}, k * 0.01)
    bus.event({"kind": "fault"})
    bus.publish({"k": 3}, 0.03)
    bus.close()
    assert order == [("s", 0), ("s", 1), ("s", 2), ("e", "fault"), ("s", 3)]


def test_a_stuck_sink_never_blocks_publishing_and_drops_the_oldest():
    release = threading.Event()

    class Stuck:
        def __init__(self):
            self.got = []

        def on_samples(self, b):
            release.wait(5)
            self.got.append(b[0]["seq"])

        def on_event(self, e):
            pass

    sink = Stuck()
    bus = SampleBus([sink], batch_s=0.0, max_pending=4)
    for k in range(50):                               # one batch per record; the sink is stuck on the first
        bus.publish({"k": k}, k * 0.01)
    assert bus.dropped_batches >= 40
    release.set()
    bus.close()
    assert sink.got[-1] == 49                         # the newest are kept
    assert bus.dropped_samples == bus.dropped_batches


def test_lossless_mode_waits_for_the_sink_instead_of_dropping():
    sink = ListSink()
    bus = SampleBus([sink], batch_s=0.0, max_pending=2, lossless=True)
    for k in range(500):
        bus.publish({"k": k}, k * 0.01)
    bus.close()
    assert bus.dropped_batches == 0 and len(sink.samples) == 500


def test_a_failing_sink_does_not_stop_the_others():
    class Broken:
        def on_samples(self, b):
            raise RuntimeError("disk full")

        def on_event(self, e):
            raise RuntimeError("disk full")

    good = ListSink()
    bus = SampleBus([Broken(), good], deliver="thread")
    for k in range(10):
        bus.publish({"k": k}, k * 0.01)
    bus.event({"kind": "state"})
    bus.close()
    assert len(good.samples) == 10 and good.kinds() == ["state"] and bus.sink_errors >= 2
