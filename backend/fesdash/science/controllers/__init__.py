"""Controllers behind one protocol (DESIGN.md section 5): ``hybrid-adrc``, ``hybrid-adrc-paper``,
``ladrc``, ``pid``, ``pid-plain``."""

from fesdash.science.controllers.base import Controller, ControllerError
from fesdash.science.controllers.hybrid_adrc import AdrcController
from fesdash.science.controllers.pid import PidController
from fesdash.science.controllers.registry import (
    CONTROLLER_NAMES,
    PRESETS,
    design_controller,
    make_controller,
)

__all__ = ["CONTROLLER_NAMES", "PRESETS", "AdrcController", "Controller", "ControllerError", "PidController",
           "design_controller", "make_controller"]
