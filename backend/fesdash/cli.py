"""``fesdash``: the command line (DESIGN.md section 5).

This module only builds the parser and dispatches. Each command lives in a module of ``fesdash.tools``
that exposes ``register(subparsers)``; the module's ``register`` adds its parser and sets ``func``.
A command appears here only once it works.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from fesdash import __version__

#: The modules of ``fesdash.tools`` that provide commands, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "fesdash.tools.serve",
    "fesdash.tools.bench",
    "fesdash.tools.simulate",
    "fesdash.tools.session_sim",
    "fesdash.tools.user",
    "fesdash.tools.db",
    "fesdash.tools.estop",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fesdash",
        description="FES force-tracking sessions with hybrid ADRC: dashboard, simulation and tools.",
    )
    parser.add_argument("--version", action="version", version=f"fesdash {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    result = args.func(args)
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
