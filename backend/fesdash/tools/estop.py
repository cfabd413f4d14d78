"""``fesdash estop``: the emergency stop from the station's shell, without credentials.

It sends a datagram to the control process's local e-stop socket (``estop.sock`` in the data directory,
``FESDASH_DATA_DIR``), which the control loop reads ahead of everything else: it stops even when the web
process is stuck or gone (``docs/safety.md``, "The e-stop never waits"). The station answers with its
state. ``--url`` sends it over HTTP to a dashboard instead (for a station whose data directory is not
this machine's), never through a proxy.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import urllib.error
import urllib.request

from fesdash.config import SettingsError, load_settings
from fesdash.runtime.latch import estop_socket_path

SOURCE = "cli"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("estop", help="emergency stop: stimulation to zero now, latched",
                              description="Emergency stop of this station's control process; needs no "
                                          "log-in.")
    p.add_argument("--url", help="instead: the dashboard's base URL, over HTTP (no proxy is ever used)")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the answer (default 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.url:
        return _over_http(args.url.rstrip("/"), args.timeout)
    try:
        settings = load_settings()
    except SettingsError as exc:
        print(f"fesdash estop: {exc}", file=sys.stderr)
        return 2
    return _over_socket(estop_socket_path(settings.data_dir), args.timeout)


def _over_socket(path: str, timeout_s: float) -> int:
    if not os.path.exists(path):
        print(f"fesdash estop: no control process is running for the data directory of {path} (no e-stop "
              "socket); nothing is stimulated by fesdash from it. If a stimulator is on, use its own "
              "emergency switch.", file=sys.stderr)
        return 1
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        sock.bind("")               # an autobound address, so that the control process can answer
        sock.settimeout(timeout_s)
        sock.sendto(SOURCE.encode(), path)
        state, _ = sock.recvfrom(64)
    except (ConnectionRefusedError, FileNotFoundError):
        print(f"fesdash estop: the control process of {path} is not running; nothing is stimulated by "
              "fesdash from it. If a stimulator is on, use its own emergency switch.", file=sys.stderr)
        return 1
    except (TimeoutError, OSError) as exc:
        print(f"fesdash estop: the e-stop was sent but the control process did not confirm it ({exc}); "
              "use the stimulator's own emergency switch now.", file=sys.stderr)
        return 1
    finally:
        sock.close()
    print(f"emergency stop: the station is in state {state.decode(errors='replace')!r}, latched until a "
          "clinician releases it")
    return 0


def _over_http(base: str, timeout_s: float) -> int:
    request = urllib.request.Request(f"{base}/api/estop", data=json.dumps({"source": SOURCE}).encode(),
                                     headers={"Content-Type": "application/json"}, method="POST")
    # No proxy, whatever http_proxy says: a stop must go straight to the station.
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    try:
        with opener.open(request, timeout=timeout_s) as response:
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
