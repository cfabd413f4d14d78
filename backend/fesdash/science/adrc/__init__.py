"""The blocks of active disturbance rejection control (paper sec. 2.3, MATH.md section 3), each small and
tested on its own: ``fhan`` and the tracking differentiator (``td``), ``fal``, the extended state observer
(``eso``) and the nonlinear state error feedback (``nlsef``)."""

from fesdash.science.adrc.eso import EsoConfig, ExtendedStateObserver, linear_eso_config
from fesdash.science.adrc.fal import fal
from fesdash.science.adrc.fhan import fhan, fhan_fsg, fhan_han2008
from fesdash.science.adrc.nlsef import Nlsef, NlsefConfig
from fesdash.science.adrc.td import TrackingDifferentiator

__all__ = ["EsoConfig", "ExtendedStateObserver", "linear_eso_config", "fal", "fhan", "fhan_fsg",
           "fhan_han2008", "Nlsef", "NlsefConfig", "TrackingDifferentiator"]
