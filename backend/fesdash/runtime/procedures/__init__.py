"""The session's procedures as per-tick state machines (DESIGN.md sections 2 and 3): the max-voltage test,
the identification run and the tracking run. Each is stepped once per control tick by the station, asks
for one stimulation command, and never talks to a device: its command goes through the safety gate."""

from fesdash.runtime.procedures.base import Procedure, Step

__all__ = ["Procedure", "Step"]
