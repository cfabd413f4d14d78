"""The Hasomed RehaStim2 over ScienceMode2 (document v1.24): ``framing`` (packets, stuffing, CRC-8),
``commands`` (the stimulation commands and their codes), ``settings`` (how the control signal becomes
pulses), ``driver`` (the :class:`~fesdash.devices.base.Stimulator`)."""
