"""``python -m fesdash.devices.emulators``: emulated RehaStim2 (or line stimulator) and line force sensor on
pseudo-terminals, coupled through a virtual participant, in real time. It prints the ``--stimulator`` and
``--sensor`` arguments for ``fesdash serve`` and runs until interrupted."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from fesdash.devices.clock import MonotonicClock
from fesdash.devices.emulators.coupling import DEFAULT_FULL_SCALE_NC
from fesdash.devices.emulators.station import STIMULATOR_KINDS, EmulatedDevices
from fesdash.devices.participants import load_participant


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m fesdash.devices.emulators", description=__doc__)
    parser.add_argument("--stimulator", choices=STIMULATOR_KINDS, default="sciencemode2",
                        help="which stimulator to emulate (default sciencemode2, a RehaStim2)")
    parser.add_argument("--participant", default="paper", help="a preset name or a participant JSON file")
    parser.add_argument("--seed", type=int, default=None, help="noise seed (default: the file's)")
    parser.add_argument("--sample-period", type=float, default=0.01, help="sensor sample period in s")
    parser.add_argument("--full-scale-nc", type=float, default=DEFAULT_FULL_SCALE_NC,
                        help="RehaStim2 charge per pulse (us x mA) that is intensity 100 for the participant")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--no-realtime", dest="realtime", action="store_false",
                        help="do not ask for a real-time priority")
    return parser


def _ask_for_realtime() -> str:
    """The emulators stand in for firmware, whose timing the host's load does not disturb: ask for
    SCHED_FIFO priority 5, below the control loop's 10 (runtime.loop), best effort. The loop sleeps in
    select() between samples, so it never holds a core.

    Firmware has a processor of its own; so the emulators keep off the core the control loop pins itself
    to (the last one, ``runtime.loop.tune_for_realtime``) where there is another: on it they would wait for
    the loop's ticks (and for any other real-time process there), and a late emulator is a silent sensor."""
    notes = []
    if hasattr(os, "sched_setaffinity"):
        try:
            cpus = sorted(os.sched_getaffinity(0))
            if len(cpus) > 1:
                os.sched_setaffinity(0, set(cpus[:-1]))
                notes.append(f"cores {','.join(map(str, cpus[:-1]))}")
        except OSError:
            pass
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
        notes.insert(0, "SCHED_FIFO 5")
    except (OSError, AttributeError):
        notes.insert(0, "default scheduling (no permission for a real-time priority)")
    return ", ".join(notes)


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        spec = load_participant(args.participant)
    except (ValueError, OSError) as exc:
        print(f"--participant: {exc}", file=sys.stderr)
        return 2
    # a SIGTERM ends the loop like Ctrl-C does, so the pseudo-terminals are closed (the drivers see a hang-up)
    signal.signal(signal.SIGTERM, _terminate)
    scheduling = _ask_for_realtime() if args.realtime else "default scheduling"
    clock = MonotonicClock()
    devices = EmulatedDevices(spec, clock, stimulator=args.stimulator, sample_period_s=args.sample_period,
                              seed=args.seed, full_scale_nc=args.full_scale_nc, realtime=True)
    print(f"stimulator ({args.stimulator}): {devices.stimulator_pty.path}")
    print(f"force sensor (line): {devices.sensor_pty.path}")
    print(f"scheduling: {scheduling}")
    print(f"run: fesdash serve --stimulator {devices.stimulator_spec} --sensor {devices.sensor_spec}",
          flush=True)
    start = clock.now()
    seen_events = 0
    seen_gaps = 0
    try:
        while args.duration is None or clock.now() - start < args.duration:
            devices.service()
            log = getattr(devices.stimulator, "log", None)
            if log is not None and len(log.events) != seen_events:
                for event in log.events[seen_events:]:
                    print(f"[{clock.now() - start:9.3f} s] stimulator: {event}", flush=True)
                seen_events = len(log.events)
            gaps = devices.sensor.late_gap_log
            if len(gaps) != seen_gaps:   # the firmware stand-in was itself late: say so, with the time
                for at, gap in gaps[seen_gaps:] if len(gaps) > seen_gaps else gaps:
                    print(f"[{at - start:9.3f} s] sensor: {gap * 1e3:.1f} ms between two writes "
                          f"(monotonic {at:.3f})", flush=True)
                seen_gaps = len(gaps)
            devices.wait(0.001)
    except KeyboardInterrupt:
        pass
    finally:
        devices.close()
        print(devices.sensor.timing_report(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
