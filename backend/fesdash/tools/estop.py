"""``fesdash estop``: the emergency stop from the station's shell, without credentials (DESIGN.md s. 3).

It posts to the running server's ``/api/estop`` (FESDASH_HOST / FESDASH_PORT, or ``--url``), which
crosses to the control process ahead of everything else and latches until a clinician releases it.
"""

from __future__ import annotations

import argparse
import json
import sys
import urllib.error
import urllib.request

from fesdash.config import SettingsError, load_settings


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("estop", help="emergency stop: stimulation to zero now, latched",
                              description="Emergency stop through the running dashboard; needs no log-in.")
    p.add_argument("--url", help="the dashboard's base URL (default http://FESDASH_HOST:FESDASH_PORT)")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the answer (default 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.url:
        base = args.url.rstrip("/")
    else:
        try:
            settings = load_settings()
        except SettingsError as exc:
            print(f"fesdash estop: {exc}", file=sys.stderr)
            return 2
        host = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
        base = f"http://{host}:{settings.port}"
    request = urllib.request.Request(f"{base}/api/estop", data=json.dumps({"source": "cli"}).encode(),
                                     headers={"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=args.timeout) as response:
            body = json.loads(response.read() or b"{}")
    except urllib.error.HTTPError as exc:
        print(f"fesdash estop: the server answered {exc.code}: {exc.read().decode(errors='replace')}",
              file=sys.stderr)
        return 1
    except (urllib.error.URLError, TimeoutError, OSError) as exc:
        print(f"fesdash estop: cannot reach the dashboard at {base} ({exc}); use the stimulator's own "
              "emergency switch", file=sys.stderr)
        return 1
    print(f"emergency stop: {body.get('detail', body)}")
    return 0
