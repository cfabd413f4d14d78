"""``fesdash serve``: start the dashboard (uvicorn, exactly one worker, DESIGN.md section 2)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fesdash.config import Settings, SettingsError, load_settings


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("serve", help="start the dashboard",
                              description="Start the dashboard. Flags override the FESDASH_* settings.")
    p.add_argument("--host", help="address to listen on (FESDASH_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (FESDASH_PORT, default 8000)")
    p.add_argument("--stimulator", help="virtual or KIND:PORT (FESDASH_STIMULATOR)")
    p.add_argument("--sensor", dest="force_sensor", help="virtual or line:PORT (FESDASH_FORCE_SENSOR)")
    p.add_argument("--participant", dest="virtual_participant",
                   help="virtual participant: preset name or FILE.json (FESDASH_VIRTUAL_PARTICIPANT)")
    p.add_argument("--speed", dest="virtual_speed", type=float,
                   help="virtual clock speed, 1 = real time, 0 = as fast as possible (FESDASH_VIRTUAL_SPEED)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        settings = load_settings(host=args.host, port=args.port, stimulator=args.stimulator,
                                 force_sensor=args.force_sensor, virtual_participant=args.virtual_participant,
                                 virtual_speed=args.virtual_speed)
    except SettingsError as exc:
        print(f"fesdash serve: {exc}", file=sys.stderr)
        return 2

    from fesdash.api.context import limit_numeric_threads

    limit_numeric_threads()  # before numpy loads: the control process keeps its core (DESIGN.md s. 2)
    from fesdash.store.engine import StoreNotMigrated, prepare_database

    try:
        note = prepare_database(settings.database_url)
    except StoreNotMigrated as exc:
        print(f"fesdash serve: {exc}", file=sys.stderr)
        return 2
    if note:
        print(f"fesdash serve: {note}", file=sys.stderr)

    import uvicorn

    from fesdash.api.app import create_app

    app = create_app(settings)
    # One worker: the station has one control process and one set of devices (DESIGN.md section 2).
    uvicorn.run(app, **uvicorn_options(settings))
    return 0


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """How uvicorn is started. Its proxy headers are off: uvicorn would otherwise believe
    ``X-Forwarded-For`` from 127.0.0.1 by default, so anyone on the station could choose the address the
    log-in limit and the audit log see. fesdash reads the header itself, and only from the peers in
    ``FESDASH_TRUSTED_PROXIES`` (``api.auth.core.client_ip``)."""
    return {"host": settings.host, "port": settings.port, "workers": 1, "log_level": "info",
            "proxy_headers": False, "forwarded_allow_ips": []}
