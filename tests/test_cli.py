from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from fesdash.cli import build_parser, main


def _listed_commands() -> list[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return list(sub.choices)


def test_help_lists_only_commands_that_have_a_handler():
    parser = build_parser()
    commands = _listed_commands()
    assert "serve" in commands
    assert all(name in parser.format_help() for name in commands)
    for path, leaf in _leaf_parsers(parser):
        assert callable(leaf.get_default("func")), " ".join(path)


def _leaf_parsers(parser, path=()):
    """Every runnable command, nested ones (``bench NAME``) included."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, child in subs[0].choices.items():
        yield from _leaf_parsers(child, (*path, name))


def test_every_benchmark_of_the_design_is_runnable():
    leaves = {" ".join(p) for p, _ in _leaf_parsers(build_parser())}
    for name in ("loop", "sim", "identification", "paper", "api"):
        assert f"bench {name}" in leaves


@pytest.mark.parametrize("command", _listed_commands())
def test_each_command_answers_help(command):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "fesdash.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("fesdash ")


def test_serve_refuses_bad_setting_naming_it(capsys):
    assert main(["serve", "--port", "0"]) == 2
    assert "FESDASH_PORT" in capsys.readouterr().err
