"""``motlee-graph replay LOG.mcap [--method METHOD] --output OUT.mcap [--config FILE.yaml] [--foxglove VIZ.mcap]``:
the log format's replay contract, optionally with a Foxglove Studio file."""

from __future__ import annotations

import argparse
import sys

from .common import add_command, add_config, add_lenient, add_method, add_output, add_quiet


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "replay",
        help="replay a log through the robot team with an alignment method",
        description=(
            "Run one robot node per scenario robot over the log and write their tracks and frame alignments "
            "(docs/log-format.md, replay contract). Methods other than 'groundtruth' never read ground truth. "
            "The resolved config is written beside the output as OUT.config.yaml."
        ),
        examples=(
            "motlee-graph replay data/static.mcap --output out/graph.mcap",
            "motlee-graph replay data/mobile.mcap --method arun --output out/arun.mcap --foxglove out/viz.mcap",
        ),
    )
    parser.add_argument("log", metavar="LOG", help="input log (LOG.mcap)")
    add_method(parser)
    add_output(parser, "output file (OUT.mcap); the resolved config goes beside it as OUT.config.yaml")
    add_config(parser, "the run")
    parser.add_argument(
        "--foxglove",
        metavar="VIZ.mcap",
        help="also write a Foxglove Studio file (poses, tracks with 2-sigma ellipses, ground truth, frames)",
    )
    add_lenient(parser)
    add_quiet(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..replay import replay

    result = replay(
        args.log,
        args.method,
        args.output,
        args.config,
        progress=not args.quiet,
        lenient=args.lenient,
        foxglove=args.foxglove,
    )
    per_frame = max(result.node_seconds_per_frame.values(), default=0.0) * 1e3
    print(
        f"{result.method}: {result.frames} frames ({result.log_duration:.1f} s of log) in {result.wall_time:.1f} s; "
        f"slowest robot {per_frame:.2f} ms/frame -> {result.output} (config {result.config_path})"
    )
    if args.foxglove:
        print(f"  Foxglove file -> {args.foxglove}")
    for robot, reasons in result.rejected_messages.items():
        print(f"  {robot} rejected messages: {reasons}", file=sys.stderr)
    for robot, count in result.frames_without_odometry.items():
        silent = result.frames_unreported.get(robot, 0)
        if silent == count:
            note = f"no odometry in {count} of {result.frames} frames: it reported nothing in them"
        elif silent:
            note = f"{count} frames without odometry ({silent} before its first: nothing reported; tracks coasted)"
        else:
            note = f"{count} frames without odometry (tracks coasted)"
        print(f"  {robot}: {note}", file=sys.stderr)
    if result.log_rejections:
        print(f"  {result.log_rejections} bad log messages skipped (--lenient)", file=sys.stderr)
    return 0
