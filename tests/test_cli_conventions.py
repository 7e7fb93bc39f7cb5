"""One CLI convention: the same flag means the same thing in every command, and every --help has examples
that parse."""

from __future__ import annotations

import argparse
import shlex

import pytest

from motlee_graph.cli import build_parser

CONVENTION = {
    # flag: (action class, metavar, default)
    "--output": (argparse._StoreAction, "FILE", None),
    "--output-dir": (argparse._StoreAction, "DIR", None),
    "--config": (argparse._StoreAction, "FILE|NAME", None),
    "--method": (argparse._StoreAction, None, "graph"),
    "--json": (argparse._StoreTrueAction, None, False),
    "--quiet": (argparse._StoreTrueAction, None, False),
    "--lenient": (argparse._StoreTrueAction, None, False),
    "--engine": (argparse._StoreAction, None, "local"),
    "--scheduler": (argparse._StoreAction, "ADDRESS", None),
}
RETIRED = {"--out", "--out-dir", "--no-progress"}
"""Flags of 0.1.0 that now have one name everywhere (--output, --output-dir, --quiet)."""


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {flag: action for action in parser._actions for flag in action.option_strings}


COMMANDS = _commands()


def test_every_command_is_there():
    expected = {"info", "replay", "evaluate", "compare", "plot", "node", "launch", "simulate", "import-mrclam"}
    assert expected <= set(COMMANDS)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_convention_flags_mean_one_thing(name):
    options = _options(COMMANDS[name])
    assert not RETIRED & set(options), f"{name} still has {RETIRED & set(options)}"
    for flag, (kind, metavar, default) in CONVENTION.items():
        if flag in options:
            action = options[flag]
            assert type(action) is kind, (name, flag)
            assert action.metavar == metavar, (name, flag, action.metavar)
            assert action.default == default, (name, flag, action.default)
    if "--output" in options:
        assert options["-o"] is options["--output"], name
    if "--quiet" in options:
        assert options["-q"] is options["--quiet"], name


def test_a_flag_shared_by_commands_has_one_kind_and_default():
    seen: dict[str, tuple] = {}
    for name, parser in sorted(COMMANDS.items()):
        for flag, action in _options(parser).items():
            if flag in ("-h", "--help"):
                continue
            shape = (type(action).__name__, action.default, action.type)
            first = seen.setdefault(flag, (name, shape))
            assert first[1] == shape, f"{flag}: {first[0]} has {first[1]}, {name} has {shape}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_ends_with_examples_that_parse(name):
    parser = COMMANDS[name]
    epilog = parser.epilog or ""
    assert epilog.startswith("example:"), f"{name} --help has no example"
    lines = [line.strip() for line in epilog.splitlines()[1:] if line.strip()]
    assert lines and any(line.startswith(f"motlee-graph {name} ") for line in lines)
    assert f"motlee-graph {name}" in parser.format_help().split("example:")[-1]
    top = build_parser()
    for line in lines:
        words = shlex.split(line.split(" > ")[0])
        assert words[0] == "motlee-graph", line
        args = top.parse_args(words[1:])  # raises SystemExit on a bad example
        assert args.command == words[1]
