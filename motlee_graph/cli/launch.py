"""``motlee-graph launch LOG --transport zenoh --output OUT.mcap ...``: a team as one process per robot."""

from __future__ import annotations

import argparse
import sys

from .common import add_command, add_config, add_json, add_method, add_output, non_negative_float
from .node import add_fault_arguments, fault_config


def register(subparsers) -> None:
    parser = add_command(
        subparsers,
        "launch",
        help="run the team as one process per robot on this machine (Zenoh over loopback) and merge the outputs",
        description=(
            "Start one 'motlee-graph node' process per robot of LOG's scenario, talking over Zenoh on loopback TCP "
            "endpoints (multicast scouting off), wait for them, and merge their outputs into OUT, which "
            "'motlee-graph evaluate LOG OUT' scores. Child processes are cleaned up on any error or Ctrl-C. "
            "Needs the zenoh extra (pip install 'motlee_graph[zenoh]')."
        ),
        examples=(
            "motlee-graph launch data/static.mcap --output out/team.mcap",
            "motlee-graph evaluate data/static.mcap out/team.mcap",
            "motlee-graph launch data/mobile.mcap --method arun --drop-probability 0.2 --output out/lossy.mcap",
        ),
    )
    parser.add_argument("log", metavar="LOG", help="input log (LOG.mcap)")
    parser.add_argument("--transport", default="zenoh", choices=["zenoh"], help="network transport (zenoh)")
    add_output(parser, "merged output file (OUT.mcap)")
    add_method(parser, groundtruth=False)
    add_config(parser, "every node")
    parser.add_argument("--workdir", help="where the nodes' files go (default OUT.nodes/)")
    parser.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config for every node")
    parser.add_argument(
        "--timeout", type=non_negative_float, metavar="SECONDS", help="give up (and clean up) after this long"
    )
    add_fault_arguments(parser)
    parser.add_argument(
        "--partition",
        action="append",
        default=[],
        metavar="A-B:START:END",
        help="A and B cannot talk for messages stamped START-END s after the first frame",
    )
    parser.add_argument(
        "--crash",
        action="append",
        default=[],
        metavar="ROBOT:AT[:RESTART]",
        help="ROBOT kills itself at AT s of the log and restarts RESTART s later",
    )
    add_json(parser, "the run's statistics")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from ..runtime.launcher import CrashPlan, LaunchError, LaunchInterrupted, LaunchOptions, PartitionPlan, launch

    options = LaunchOptions(
        log=Path(args.log),
        output=Path(args.output),
        method=args.method,
        config=args.config,
        faults=fault_config(args),
        partitions=tuple(PartitionPlan.parse(p) for p in args.partition),
        crashes=tuple(CrashPlan.parse(c) for c in args.crash),
        pace=args.pace,
        workdir=Path(args.workdir) if args.workdir else None,
        timeout=args.timeout,
        zenoh_config=args.zenoh_config,
        verbose=args.verbose,
    )
    try:
        result = launch(options)
    except LaunchInterrupted as interrupt:
        print(f"motlee-graph launch: {interrupt.summary}", file=sys.stderr)
        return 128 + interrupt.signum
    except LaunchError as error:  # one line: the nodes' logs hold the details
        print(f"motlee-graph launch: error: {error.summary}", file=sys.stderr)
        return 1
    if args.json:
        print(
            json.dumps(
                {"output": str(result.output), "wall_time": result.wall_time, "nodes": list(result.nodes)}, indent=1
            )
        )
        return 0
    rates = result.bytes_per_robot_per_second()
    print(f"{len(result.nodes)} node runs in {result.wall_time:.1f} s -> {result.output} (config {result.config_path})")
    for robot, rate in rates.items():
        print(
            f"  {robot}: {result.merge.frames_with_tracks[robot]}/{result.merge.frames} frames with tracks, "
            f"{rate / 1000:.1f} kB/s sent, late {result.totals('late')[robot]}, "
            f"deadline misses {result.totals('deadline_misses')[robot]}, "
            f"rejected {result.totals('transport_rejected')[robot] + result.totals('peer_rejected')[robot]}",
            file=sys.stdout,
        )
    return 0
