"""Serial drivers: what one control tick costs in driver calls, against the emulators over pseudo-terminals.

Each tick (virtual time, 10 ms): the emulators run, then the tick's driver calls are timed as the runtime
makes them (``sensor.read_latest``, both ``poll_error``s, ``stimulator.write`` with a sine command,
``keep_alive``), in wall time and in the thread's CPU time. They say whether the drivers ever hold the tick
up: they must not wait for the device, so wall time far above CPU time is the scheduler's doing. The
counts say what went over the line: RehaStim2 updates per second (at most one per stimulation period) and
watchdog packets, line-protocol lines per second.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from fesdash.config import load_settings
from fesdash.devices.clock import ManualClock
from fesdash.devices.emulators.station import STIMULATOR_KINDS, EmulatedDevices
from fesdash.devices.factory import make_opener
from fesdash.devices.participants import load_participant
from fesdash.devices.sciencemode2.commands import Command
from fesdash.devices.serial_port import hand_over

PERIOD_S = 0.01


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=3000, help="control ticks per stimulator kind")


def _run_kind(kind: str, ticks: int) -> dict:
    clock = ManualClock()
    emulated = EmulatedDevices(load_participant("paper"), clock, stimulator=kind)
    settings = load_settings(stimulator=emulated.stimulator_spec, force_sensor=emulated.sensor_spec)
    devices = make_opener(settings)("serial", None, clock, PERIOD_S)
    stim, sensor = devices.stimulator, devices.sensor
    top = stim.intensity_range[1]
    costs_us: list[float] = []
    cpu_us: list[float] = []
    errors = []
    samples = 0
    try:
        for k in range(1, ticks + 1):
            clock.advance(k * PERIOD_S - clock.now())
            emulated.service()
            hand_over(stim._port, sensor._port)  # lock-step: the emulators' bytes are there at the tick
            t0 = time.perf_counter()
            c0 = time.thread_time()
            sample = sensor.read_latest()
            error = stim.poll_error() if k > 60 else None  # the first 0.6 s: the ScienceMode2 handshake
            error = error or sensor.poll_error()
            command = 0.0 if k < 60 else 0.3 * top * (1 + math.sin(2 * math.pi * k * PERIOD_S / 4.0))
            stim.write(command)
            stim.keep_alive()
            costs_us.append((time.perf_counter() - t0) * 1e6)
            cpu_us.append((time.thread_time() - c0) * 1e6)
            samples += sample is not None
            if error:
                errors.append(error)
                break
        result = {"ticks": len(costs_us), "tick_cost_us": _summary(costs_us),
                  "tick_cpu_us": _summary(cpu_us), "samples_read": samples,
                  "errors": errors}
        emulator = emulated.stimulator
        if kind == "sciencemode2":
            counts = emulator.log.counts
            seconds = len(costs_us) * PERIOD_S
            result["updates_per_s"] = round(counts.get(Command.START_CHANNEL_LIST_MODE, 0) / seconds, 2)
            result["watchdogs"] = counts.get(Command.WATCHDOG, 0)
        else:
            result["lines_per_s"] = round(emulator.lines_received / (len(costs_us) * PERIOD_S), 2)
        return result
    finally:
        stim.close()
        sensor.close()
        emulated.close()


def _summary(values: list[float]) -> dict:
    ordered = sorted(values)
    p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
    return {"median": round(statistics.median(values), 1), "mean": round(statistics.fmean(values), 1),
            "p99": round(p99, 1), "max": round(ordered[-1], 1)}


def run(args: argparse.Namespace) -> dict:
    ticks = max(100, int(getattr(args, "ticks", 3000)))
    return {kind: _run_kind(kind, ticks) for kind in STIMULATOR_KINDS}


def format_text(result: dict) -> str:
    lines = []
    for kind, r in result.items():
        cost, cpu = r["tick_cost_us"], r["tick_cpu_us"]
        extra = (f"{r['updates_per_s']} updates/s, {r['watchdogs']} watchdogs" if kind == "sciencemode2"
                 else f"{r['lines_per_s']} lines/s")
        lines.append(f"{kind}: {r['ticks']} ticks, driver calls per tick median {cost['median']} us, "
                     f"mean {cost['mean']} us, p99 {cost['p99']} us, max {cost['max']} us (CPU time: median "
                     f"{cpu['median']}, p99 {cpu['p99']}, max {cpu['max']} us); {r['samples_read']} samples; "
                     f"{extra}; errors: {r['errors'] or 'none'}")
    return "\n".join(lines)
