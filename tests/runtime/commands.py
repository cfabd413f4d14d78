"""Tests name station commands in snake case (``"start_tracking"``); this builds the typed message."""

from __future__ import annotations

from typing import Any

from fesdash.runtime import messages as msg

BY_NAME: dict[str, type[msg.Command]] = {
    "open_session": msg.OpenSession, "close_session": msg.CloseSession,
    "confirm_checklist": msg.ConfirmChecklist, "tare": msg.Tare, "set_limits": msg.SetLimits,
    "start_max_voltage_test": msg.StartMaxVoltageTest, "mark_tolerance": msg.MarkTolerance,
    "start_identification": msg.StartIdentification, "start_tracking": msg.StartTracking,
    "participant_stop": msg.ParticipantStop, "stop": msg.Stop, "release_estop": msg.ReleaseEstop,
    "clear_fault": msg.ClearFault, "status": msg.GetStatus, "reset_loop_stats": msg.ResetLoopStats,
}


def command(name: str, **kwargs: Any) -> msg.Command:
    return BY_NAME[name](**kwargs)


def run(station: Any, name: str, **kwargs: Any) -> Any:
    """``station.handle`` of the named command; ``"estop"`` is the station's own e-stop (it has its own
    channel in the control process, not a command)."""
    if name == "estop":
        station.estop(kwargs.get("source", "unknown"))
        return station.status()
    return station.handle(command(name, **kwargs))
