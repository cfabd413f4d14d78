"""Sample payloads of ``GET /api/trials/{id}/samples?format=json`` as a list of records, whatever the
layout the server chose (records, ``{"samples": [...]}``, or columns)."""

from __future__ import annotations

from typing import Any


def records(payload: Any) -> list[dict]:
    if isinstance(payload, list):
        return payload
    for key in ("samples", "records"):
        if isinstance(payload.get(key), list):
            return payload[key]
    cols = payload.get("columns") if isinstance(payload.get("columns"), dict) else None
    cols = cols or (payload["samples"] if isinstance(payload.get("samples"), dict) else payload)
    if isinstance(payload.get("columns"), list) and isinstance(payload.get("rows"), list):
        return [dict(zip(payload["columns"], row, strict=True)) for row in payload["rows"]]
    n = len(cols["t_s"])
    keys = [k for k, v in cols.items() if isinstance(v, list) and len(v) == n]
    return [{k: cols[k][i] for k in keys} for i in range(n)]
