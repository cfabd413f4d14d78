"""The hardware boundary: the ``Stimulator`` and ``ForceSensor`` interfaces, the virtual participant
(a device wrapper around ``science``'s plant, with noise, fatigue, tolerance and its own clock), the serial
drivers (ScienceMode2, line-protocol stimulator and force sensor) and their pseudo-terminal emulators.

May import ``fesdash.science`` and pyserial.
"""
