"""The live stream's bookkeeping, in the browser: sequence gaps are found and counted (never papered
over), and a new trial starts a new count; sample payloads in the server's column layout become
records."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.e2e

FEED = """async (messages) => {
  const { LiveStream } = await import('/js/live.js');
  const gaps = [];
  const got = [];
  const s = Object.create(LiveStream.prototype);
  Object.assign(s, { lastSeq: null, received: 0, dropped: 0,
                     handlers: { onGap: (g) => gaps.push(g), onSamples: (x) => got.push(x.length),
                                 onEvent: (e) => got.push('event:' + e.kind) } });
  for (const m of messages) s.receive(JSON.stringify(m));
  return { gaps, got, dropped: s.dropped, received: s.received };
}"""


def batch(trial, seqs, dropped=None):
    msg = {"type": "samples", "session_id": 1, "seq_first": seqs[0], "seq_last": seqs[-1],
           "samples": [{"seq": q, "trial_id": trial, "t_s": q * 0.01, "force_n": 1.0} for q in seqs]}
    if dropped is not None:
        msg["dropped"] = dropped
    return msg


def test_sequence_gaps_are_counted_per_trial(page, server):
    page.goto("/#/login")
    out = page.evaluate(FEED, [
        {"type": "hello", "session_id": 1},
        batch("7", [1, 2, 3, 4]),
        batch("7", [5, 6]),
        batch("7", [10, 11], dropped=1),            # 7, 8, 9 never arrived
        {"type": "event", "event": {"kind": "procedure_finished", "trial_id": "7"}},
        batch("8", [40, 41]),                        # a new trial: the station's counter ran on
        batch("8", [42]),
    ])
    assert out["received"] == 11
    assert out["got"] == [4, 2, 2, "event:procedure_finished", 2, 1]
    assert out["dropped"] == 0  # counted per trial: trial 8 has lost nothing
    assert len(out["gaps"]) == 1
    gap = out["gaps"][0]
    assert gap["missing"] == 3 and gap["total"] == 3 and gap["at_t_s"] == pytest.approx(0.10)


def test_column_payload_becomes_records(page, server):
    page.goto("/#/login")
    records = page.evaluate("""async () => {
      const { toRecords, steadyPoints } = await import('/js/samples.js');
      const payload = {meta: {}, units: {}, columns: ['t_s', 'stimulation', 'force_n'],
                       samples: {t_s: [0, 0.5, 1.0, 1.5, 2.0, 2.5], stimulation: [10, 10, 10, 20, 20, 20],
                                 force_n: [0, 1, 2, 5, 6, 7]}};
      return { rows: toRecords(payload), steady: steadyPoints(toRecords(payload), 0.9) };
    }""")
    assert records["rows"][3] == {"t_s": 1.5, "stimulation": 20, "force_n": 5}
    assert len(records["rows"]) == 6
    # Each held level gives the mean force from 60 % of its samples on: here the last two of three.
    assert records["steady"] == [{"u": 10, "f": 1.5}, {"u": 20, "f": 6.5}]
