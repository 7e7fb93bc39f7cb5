"""The ``motlee-graph`` command line. Each command is a thin shell over a library function.

Built-in commands live in this package, one module each, exposing ``register(subparsers)``. Front ends
(``frontends/``) add theirs through the ``motlee_graph.commands`` entry-point group, so the library never
imports them.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from importlib.metadata import entry_points

from .. import __version__

BUILTIN_COMMANDS = ("info", "replay", "evaluate", "compare", "plot", "node", "launch")


def version_text() -> str:
    """The release with the formats it reads and writes: what a user reports and what peers must share."""
    from ..io.messages import LOG_FORMAT_VERSION
    from ..transport.wire import WIRE_VERSION

    return f"motlee-graph {__version__} (log format {LOG_FORMAT_VERSION}, wire format {WIRE_VERSION})"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="motlee-graph",
        description="Distributed multi-robot tracking with frame alignment (MOTLEE + GTSAM smoother).",
    )
    parser.add_argument("--version", action="version", version=version_text())
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-v, -vv)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in BUILTIN_COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as error:
            if error.name != f"{__name__}.{name}":
                raise
            continue
        module.register(subparsers)
    for entry in sorted(entry_points(group="motlee_graph.commands"), key=lambda e: e.name):
        try:
            register = entry.load()
        except Exception as error:  # a broken plugin must not take the other commands down
            logging.getLogger(__name__).warning("command %r (%s) is unavailable: %s", entry.name, entry.value, error)
            continue
        register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from ..extras import MissingExtra

    try:
        return int(args.func(args) or 0)
    except (FileNotFoundError, ValueError, MissingExtra) as error:
        print(f"motlee-graph {args.command}: error: {error}", file=sys.stderr)
        return 1
    except OSError as error:  # the system refused a file (permissions, a full disk, ...): one line, exit 1
        where = f"{error.filename}: " if error.filename else ""
        print(f"motlee-graph {args.command}: error: {where}{error.strerror or error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
