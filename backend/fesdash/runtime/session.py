"""What a station holds for one clinical session: its devices, its gate, its input monitor, its checklist."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fesdash.devices.clock import ManualClock
from fesdash.runtime.gate import SafetyGate
from fesdash.runtime.monitor import InputMonitor

#: ``opener(device, participant, clock, period_s) -> DeviceSet``; ``device`` is "virtual" or "serial".
DeviceOpener = Callable[[str, Any, ManualClock, float], Any]


class Session:
    def __init__(self, session_id: int, devices: Any, gate: SafetyGate, monitor: InputMonitor) -> None:
        self.session_id = session_id
        self.devices = devices
        self.gate = gate
        self.monitor = monitor
        self.checklist_confirmed = False
        self.max_voltage_done = False
        self.button_was_pressed = False
