from __future__ import annotations

import pytest

from fesdash.runtime.bus import SampleBus
from fesdash.runtime.core import Station
from tests.runtime.commands import run
from tests.runtime.doubles import DoubleOpener, ListSink

PERIOD_S = 0.01


class Rig:
    """A station driven by hand on virtual time, with device doubles and an inline sink."""

    def __init__(self, maximum: float = 100.0, is_virtual: bool = True) -> None:
        self.sink = ListSink()
        self.bus = SampleBus([self.sink], deliver="inline")
        self.opener = DoubleOpener(maximum, is_virtual)
        self.station = Station(PERIOD_S, self.bus, self.opener)
        self.k = -1

    def open(self, session_id: int = 1, device: str = "virtual"):
        run(self.station, "open_session", session_id=session_id, device=device)
        return self.opener.last

    @property
    def stim(self):
        return self.opener.last.stimulator

    @property
    def sensor(self):
        return self.opener.last.sensor

    def tick(self, n: int = 1, lateness_s: float = 0.0):
        rec = None
        for _ in range(n):
            self.k += 1
            rec = self.station.tick(self.k, lateness_s)
        return rec

    def cmd(self, name: str, **kwargs):
        return run(self.station, name, **kwargs)


@pytest.fixture
def rig() -> Rig:
    return Rig()
