"""CSV and JSON exports of a trial's samples (DESIGN.md section 5).

The CSV starts with ``#`` comment lines carrying the participant code, the trial's parameters, its model
and the units, then one header row and one row per control tick. Columns: ``seq``, ``t_s``,
``reference_n``, ``force_n``, ``force_x_n``, ``force_y_n``, ``force_z_n``, ``command`` (before the gate),
``stimulation`` (after the gate, device units), ``ceiling``, ``z1``, ``z2``, ``z3``, ``flags``. Empty cells
are values the tick did not have (no reference outside tracking, no observer for PID).
"""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np

from fesdash.store.codec import COLUMNS

UNITS = {"seq": "tick", "t_s": "s", "reference_n": "N", "force_n": "N", "force_x_n": "N", "force_y_n": "N",
         "force_z_n": "N", "command": "device units (before the safety gate)",
         "stimulation": "device units (after the safety gate)", "ceiling": "device units",
         "z1": "N (ESO estimate of the force)", "z2": "N/s", "z3": "total disturbance",
         "flags": "bit mask: 1 clamped, 2 slew, 4 ramp_down, 8 estop, 16 fault, 32 stale, 64 late, "
                  "128 negative"}


def header_lines(meta: dict[str, Any]) -> list[str]:
    lines = ["# fesdash trial export"]
    for key in ("participant_code", "trial_id", "session_id", "kind", "status", "started_at", "ended_at"):
        lines.append(f"# {key}: {meta.get(key)}")
    for key in ("parameters", "model", "metrics"):
        lines.append(f"# {key}: {json.dumps(meta.get(key), sort_keys=True, allow_nan=False, default=str)}")
    lines.append("# units: " + json.dumps(UNITS))
    return lines


def _format_column(values: np.ndarray, integer: bool) -> list[str]:
    if integer:
        return [str(int(v)) for v in values]
    # repr of a float64 round-trips exactly; NaN becomes an empty cell.
    return ["" if math.isnan(v) else repr(v) for v in values.tolist()]


def samples_csv(meta: dict[str, Any], samples: dict[str, np.ndarray]) -> str:
    out = io.StringIO()
    for line in header_lines(meta):
        out.write(line.replace("\n", " ") + "\n")
    out.write(",".join(COLUMNS) + "\n")
    cols = [_format_column(samples[name], name in ("seq", "flags")) for name in COLUMNS]
    out.writelines(",".join(row) + "\n" for row in zip(*cols, strict=True))
    return out.getvalue()


def samples_json(meta: dict[str, Any], samples: dict[str, np.ndarray]) -> dict[str, Any]:
    """``{"meta": {...}, "units": {...}, "columns": [...], "samples": {column: [values]}}``; NaN -> null."""
    data = {}
    for name in COLUMNS:
        values = samples[name]
        if name in ("seq", "flags"):
            data[name] = values.astype(int).tolist()
        else:
            data[name] = [None if math.isnan(v) else v for v in values.tolist()]
    return {"meta": meta, "units": UNITS, "columns": list(COLUMNS), "samples": data}
