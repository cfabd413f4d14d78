"""``fesdash bench NAME [--json]``: the benchmarks whose figures go into ``docs/benchmarks.md``.

Each benchmark is a module of ``fesdash.tools`` with ``add_arguments(parser)`` (optional) and
``run(args) -> dict``; this module prints the dict (as JSON with ``--json``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

#: benchmark name -> module implementing it. A benchmark appears here only once it works.
BENCHMARKS: dict[str, str] = {
    "sim": "fesdash.tools.bench_sim",
    "serial": "fesdash.tools.bench_serial",
    "identification": "fesdash.tools.bench_identification",
    "paper": "fesdash.tools.bench_paper",
    "api": "fesdash.tools.bench_api",
    "loop": "fesdash.tools.bench_loop",
}


def register(subparsers: argparse._SubParsersAction) -> None:
    if not BENCHMARKS:
        return
    p = subparsers.add_parser("bench", help="run a benchmark and print its figures",
                              description="Run a benchmark; figures go into docs/benchmarks.md.")
    bench_sub = p.add_subparsers(dest="benchmark", metavar="NAME", required=True)
    for name, module_name in BENCHMARKS.items():
        module = importlib.import_module(module_name)
        bp = bench_sub.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        bp.add_argument("--json", action="store_true", help="print one JSON object")
        if hasattr(module, "add_arguments"):
            module.add_arguments(bp)
        bp.set_defaults(func=_runner(module))


def _runner(module):
    def run(args: argparse.Namespace) -> int:
        try:
            result = module.run(args)
        except ValueError as exc:  # a refused option, named in the message (e.g. --slew-per-s)
            print(f"fesdash bench {args.benchmark}: {exc}", file=sys.stderr)
            return 2
        if args.json:
            print(json.dumps(result, indent=2, sort_keys=False))
        else:
            print(module.format_text(result) if hasattr(module, "format_text") else _plain(result))
        return 0

    return run


def _plain(result: dict, indent: str = "") -> str:
    lines = []
    for key, value in result.items():
        if isinstance(value, dict):
            lines.append(f"{indent}{key}:")
            lines.append(_plain(value, indent + "  "))
        else:
            lines.append(f"{indent}{key}: {value}")
    return "\n".join(lines)
