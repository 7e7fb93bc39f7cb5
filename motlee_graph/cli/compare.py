"""``motlee-graph compare LOG [LOG...] --methods graph,arun,none,groundtruth [--reference arun]
[--paired-metrics mota] [--markdown FILE] [--json-output FILE] [--jobs N | --engine dask --scheduler ADDRESS]
[--config FILE]``: replay and score every method on every log, on this machine or on a Dask cluster, aggregate
per method, and compare each method with a reference log by log."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

from ..alignment import METHODS
from ..experiments import RunMetrics
from ..outputs import check_outputs, write_text
from .common import (
    add_command,
    add_config,
    add_engine,
    add_json,
    add_methods,
    add_output_dir,
    add_quiet,
    engine_from_args,
    name_list,
    positive_int,
)

DEFAULT_METHODS = ("graph", "arun", "none", "groundtruth")
DEFAULT_REFERENCE = "arun"


def _metrics(text: str) -> list[str]:
    return name_list(text, [item.name for item in fields(RunMetrics)], "metric")


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "compare",
        help="replay and score several methods on several logs, and aggregate",
        description=(
            "Replay every (log, method) pair, score it with the log spec's scoring protocol, and report per run "
            "and per method (mean and median over the logs): team MOTA, IDF1, MOTP, FP, FN, IDSW, 10 s window "
            "MOTA mean/min, alignment median/p95 translation and heading errors, NEES mean and fraction under "
            "7.815, replay wall time; then each method against a reference method, log by log (mean difference, "
            "standard error, 95 % interval, logs above/below, paired t-test). Runs go in parallel across "
            "processes, or on the workers of a Dask scheduler (--engine dask); the numbers depend neither on --jobs "
            "nor on the engine. The progress bar counts frames over all runs."
        ),
        examples=(
            "motlee-graph compare data/static.mcap --methods graph,arun",
            "motlee-graph compare data/mobile.mcap data/static.mcap --markdown out/compare.md "
            "--json-output out/compare.json --output-dir out/runs",
            "motlee-graph compare /shared/logs/a.mcap /shared/logs/b.mcap --engine dask --scheduler tcp://head:8786",
        ),
    )
    parser.add_argument("logs", nargs="+", metavar="LOG", help="input logs with ground truth (LOG.mcap)")
    add_methods(parser, DEFAULT_METHODS)
    parser.add_argument(
        "--reference",
        choices=METHODS,
        help=f"method the others are compared with log by log (default {DEFAULT_REFERENCE} when it is run)",
    )
    parser.add_argument("--no-paired", action="store_true", help="leave the paired differences out")
    parser.add_argument(
        "--paired-metrics",
        type=_metrics,
        default=["mota"],
        metavar="METRICS",
        help="comma-separated metrics of the paired differences (default mota; e.g. mota,idf1,translation_median)",
    )
    add_config(parser)
    parser.add_argument(
        "--jobs", type=positive_int, metavar="N", help="parallel runs (default: number of CPUs; 1 = serial)"
    )
    add_engine(parser)
    parser.add_argument("--markdown", metavar="FILE", help="also write the report as Markdown")
    parser.add_argument("--json-output", metavar="FILE", help="also write the results as JSON")
    add_json(parser, "the results")
    add_output_dir(parser, "keep every run's OUT.mcap and OUT.config.yaml here (default: a temporary directory)")
    add_quiet(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..experiments import EngineError, RunFailed, compare

    args.methods = args.methods or list(DEFAULT_METHODS)
    try:
        engine = engine_from_args(args)
    except ValueError as error:
        print(f"motlee-graph compare: {error}", file=sys.stderr)
        return 2
    logs, output_dir = args.logs, args.output_dir
    if engine is not None and engine.remote:  # a worker resolves paths on its own machine: pass absolute ones
        logs = [str(Path(log).absolute()) for log in logs]
        output_dir = None if output_dir is None else str(Path(output_dir).absolute())
    reference = args.reference
    if reference is not None and reference not in args.methods:
        print(
            f"motlee-graph compare: --reference {reference} is not among --methods {','.join(args.methods)}",
            file=sys.stderr,
        )
        return 2
    if reference is None and DEFAULT_REFERENCE in args.methods and len(args.methods) > 1:
        reference = DEFAULT_REFERENCE
    if args.no_paired:
        reference = None
    report = {"reference": reference, "paired_metrics": args.paired_metrics}
    inputs = [*args.logs, args.config if args.config and Path(args.config).exists() else None]
    check_outputs([args.markdown, args.json_output], inputs)  # before the runs, not after them
    try:
        result = compare(
            logs,
            args.methods,
            config=args.config,
            jobs=args.jobs,
            progress=not args.quiet,
            out_dir=output_dir,
            engine=engine,
        )
    except (RunFailed, EngineError) as error:
        print(f"motlee-graph compare: {error}", file=sys.stderr)
        return 1
    data = result.to_dict(reference=report["reference"], paired_metrics=report["paired_metrics"])
    if args.json:
        print(json.dumps(data, indent=2, allow_nan=False))
    else:
        print(result.format_table(**report), end="")
    # the notes go to stderr with --json, so that stdout stays one JSON document
    notes = sys.stderr if args.json else sys.stdout
    if args.markdown:
        path = write_text(args.markdown, result.to_markdown(**report), inputs=inputs)
        print(f"markdown -> {path}", file=notes)
    if args.json_output:
        path = write_text(args.json_output, json.dumps(data, indent=2, allow_nan=False) + "\n", inputs=inputs)
        print(f"json -> {path}", file=notes)
    return 0
