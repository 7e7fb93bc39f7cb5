"""The flags every command shares, so that one name always means one thing (docs: README, "Using it").

* ``LOG`` (positional) is the input log; ``-o/--output FILE`` the output file; ``--output-dir DIR`` where a
  command writes several files;
* ``--method`` (default ``graph``), ``--config FILE|NAME``, ``--lenient``, ``--json`` (print JSON instead of
  the table), ``--quiet`` (no progress bar);
* every command's ``--help`` ends with examples.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

from ..alignment import METHODS

DEFAULT_METHOD = "graph"


def add_command(subparsers, name: str, *, help: str, description: str, examples: Sequence[str]):
    """A sub-command parser whose ``--help`` ends with ``examples`` (each a command line, shown as typed)."""
    epilog = "example:\n" + "\n".join(f"  {line}" for line in examples)
    return subparsers.add_parser(
        name,
        help=help,
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def add_output(parser: argparse.ArgumentParser, what: str, *, required: bool = True) -> None:
    parser.add_argument("-o", "--output", required=required, metavar="FILE", help=what)


def add_output_dir(parser: argparse.ArgumentParser, what: str, *, required: bool = False) -> None:
    parser.add_argument("--output-dir", required=required, metavar="DIR", help=what)


def add_method(parser: argparse.ArgumentParser, *, groundtruth: bool = True) -> None:
    choices = [m for m in METHODS if groundtruth or m != "groundtruth"]
    parser.add_argument(
        "--method", default=DEFAULT_METHOD, choices=choices, help=f"frame-alignment method (default {DEFAULT_METHOD})"
    )


def add_methods(parser: argparse.ArgumentParser, default: Sequence[str]) -> None:
    """``--methods A,B,...``: the methods a command runs; None when not given (the command then takes
    ``default``, which only the help names, so that the flag is the same for every command)."""
    parser.add_argument(
        "--methods",
        type=method_list,
        default=None,
        metavar="LIST",
        help=f"comma-separated methods (default {','.join(default)}; any of {','.join(METHODS)})",
    )


def add_config(parser: argparse.ArgumentParser, what: str = "every run") -> None:
    parser.add_argument(
        "--config",
        metavar="FILE|NAME",
        help=f"YAML config for {what}, or a bundled config's name (default, mrclam); defaults otherwise",
    )


def add_lenient(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--lenient", action="store_true", help="skip log messages that break the log format, with a warning"
    )


def add_json(parser: argparse.ArgumentParser, what: str = "the result") -> None:
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON instead of a table")


def add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def add_engine(parser: argparse.ArgumentParser) -> None:
    """``--engine local|dask`` and ``--scheduler ADDRESS``: where a command's runs go (docs/sweeps.md); read them
    with :func:`engine_from_args`."""
    from ..experiments.engines import ENGINES

    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="local",
        help="where the runs go: local (a process pool on this machine; the default) or dask (the workers of a "
        "Dask distributed scheduler, see --scheduler; logs and --output-dir on a filesystem they share)",
    )
    parser.add_argument(
        "--scheduler", metavar="ADDRESS", help="the Dask scheduler's address with --engine dask, e.g. tcp://HOST:8786"
    )


def engine_from_args(args: argparse.Namespace):
    """The engine of ``--engine`` and ``--scheduler`` (None for local, the runner's default), after checking that
    they fit together and with ``--jobs`` (a cluster's workers set its parallelism).

    Raises:
        ValueError: the options do not fit, with the one-line reason.
        MissingExtra: the engine's package is not installed.
    """
    from ..experiments.engines import make_engine

    if args.engine == "local":
        if args.scheduler is not None:
            raise ValueError("--scheduler is a Dask scheduler's address: it needs --engine dask")
        return None
    if args.engine == "dask" and args.scheduler is None:
        raise ValueError("--engine dask needs --scheduler ADDRESS (e.g. tcp://HOST:8786)")
    if getattr(args, "jobs", None) is not None:
        raise ValueError(f"--jobs sets the local pool's processes; with --engine {args.engine} its workers set it")
    return make_engine(args.engine, args.scheduler)


def add_import_window(parser: argparse.ArgumentParser, default_rate: str) -> None:
    """``--start``, ``--duration`` and ``--rate`` of an importer: which window of a recording, at what frame rate
    (``default_rate`` says where the rate comes from when the option is not given)."""
    parser.add_argument(
        "--start",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="window start [s] after the start of the data common to all robots (default: 0)",
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="D",
        help="window length [s] (default: to the end of the data common to all robots)",
    )
    parser.add_argument(
        "--rate", type=positive_float, default=None, metavar="HZ", help=f"frame rate [Hz] (default: {default_rate})"
    )


# ---------------------------------------------------------------------------------------------- value types


def _number(text: str, kind, test, what: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if not (math.isfinite(value) and test(value)):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    return _number(text, float, lambda v: v >= 0, "a finite number >= 0")


def positive_float(text: str) -> float:
    return _number(text, float, lambda v: v > 0, "a finite number > 0")


def non_negative_int(text: str) -> int:
    return _number(text, int, lambda v: v >= 0, "an integer >= 0")


def positive_int(text: str) -> int:
    return _number(text, int, lambda v: v >= 1, "an integer >= 1")


def name_list(text: str, known: Sequence[str], what: str) -> list[str]:
    """A comma-separated list of names from ``known``, without repeats, in the order given."""
    names = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in names if m not in known]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown {what}(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(known)}"
        )
    return list(dict.fromkeys(names))


def method_list(text: str) -> list[str]:
    """A comma-separated list of alignment methods (:data:`motlee_graph.alignment.METHODS`)."""
    return name_list(text, METHODS, "method")


def probability(text: str) -> float:
    return _number(text, float, lambda v: 0 <= v < 1, "a probability in [0, 1)")
