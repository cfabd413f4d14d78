"""A stand-in for the web process (run by test_control_process.py): starts the control process with a
logging stimulator, gets it stimulating, prints the control process's pid, and waits to be killed."""

from __future__ import annotations

import sys
import time

from fesdash.runtime.process import ControlConfig
from fesdash.runtime.station import StationClient


def main() -> None:
    config = ControlConfig(period_s=0.01, speed=1.0, opener="tests.runtime.doubles:LoggingOpener",
                           realtime=False)
    client = StationClient(config).start()
    client.open_session("s", "virtual")
    client.start_max_voltage_test("t", start=20.0, step=5.0, step_duration_s=5.0)
    deadline = time.monotonic() + 10
    while client.refresh_status()["intensity"] <= 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    print(f"stimulating {client.pid}", flush=True)
    time.sleep(60)


if __name__ == "__main__":
    main()
    sys.exit(0)
