"""Emulated devices on pseudo-terminals (``python -m fesdash.devices.emulators``): a RehaStim2 answering as
ScienceMode2 says, a line-protocol stimulator and force sensor, coupled through one virtual participant."""
