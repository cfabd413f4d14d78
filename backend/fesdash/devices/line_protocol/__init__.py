"""The ASCII line protocol of self-built devices (``docs/hardware.md``): ``lines`` (the format),
``stimulator`` (commands with leases), ``sensor`` (timestamped three-axis samples, calibration, checks)."""
