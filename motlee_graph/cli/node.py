"""``motlee-graph node --robot R --log LOG.mcap --transport zenoh --output R.mcap ...``: one robot as a process."""

from __future__ import annotations

import argparse
import signal
import sys

from .common import (
    add_command,
    add_config,
    add_json,
    add_lenient,
    add_method,
    add_output,
    non_negative_float,
    probability,
)


def add_fault_arguments(parser: argparse.ArgumentParser) -> None:
    """The fault-injection options shared by ``node`` and ``launch``."""
    group = parser.add_argument_group("fault injection (for experiments and tests)")
    group.add_argument(
        "--drop-probability",
        type=probability,
        default=0.0,
        metavar="P",
        help="lose each message on each link with probability P",
    )
    group.add_argument(
        "--fault-seed", type=int, default=0, metavar="SEED", help="seed of the fault decisions (default 0)"
    )
    group.add_argument(
        "--delay", type=non_negative_float, default=0.0, metavar="SECONDS", help="hold every arriving message this long"
    )
    group.add_argument(
        "--jitter",
        type=non_negative_float,
        default=0.0,
        metavar="SECONDS",
        help="...plus a uniform extra delay up to this",
    )
    group.add_argument(
        "--wait-on-loss",
        action="store_true",
        help="the frame barrier waits out its deadline for injected losses, as for real ones (default: it is told)",
    )
    group.add_argument(
        "--pace",
        type=non_negative_float,
        default=0.0,
        metavar="FACTOR",
        help="keep to FACTOR x the log's clock (0: as fast as the barrier allows)",
    )


def fault_config(args: argparse.Namespace, partitions: tuple = ()):
    """The :class:`~motlee_graph.runtime.faults.FaultConfig` of :func:`add_fault_arguments`' options."""
    from ..runtime.faults import FaultConfig

    return FaultConfig(
        drop_probability=args.drop_probability,
        seed=args.fault_seed,
        delay=args.delay,
        jitter=args.jitter,
        partitions=partitions,
        wait_on_loss=args.wait_on_loss,
    )


def register(subparsers) -> None:
    # long because a node has many options; each is one declaration, read top to bottom as --help shows them
    parser = add_command(
        subparsers,
        "node",
        help="run one robot of the team as its own process, talking to its neighbours over Zenoh",
        description=(
            "Run robot R over its own log topics (odometry and detections, standing in for live sensors; never "
            "ground truth), exchanging wire-format messages with its neighbours over Zenoh (peer mode), and write "
            "its tracks and frame alignments to OUTPUT. Each frame waits for the neighbours' exchanges up to "
            "config node.frame_deadline. Needs the zenoh extra (pip install 'motlee_graph[zenoh]'). See "
            "docs/distributed.md."
        ),
        examples=(
            "motlee-graph node --robot r0 --log data/static.mcap --output out/r0.mcap --keys keys/ "
            "--listen tcp/127.0.0.1:7447 --connect tcp/127.0.0.1:7448",
            "motlee-graph node --robot r1 --log data/static.mcap --output out/r1.mcap --keys keys/ "
            "--listen tcp/127.0.0.1:7448 --connect tcp/127.0.0.1:7447",
        ),
    )
    parser.add_argument("--robot", required=True, help="the robot to run (a name from the log's /scenario)")
    parser.add_argument("--log", required=True, help="the log (LOG.mcap); only the robot's own topics are read")
    parser.add_argument("--transport", default="zenoh", choices=["zenoh"], help="network transport (zenoh)")
    add_output(parser, "this robot's output file (R.mcap)")
    add_method(parser, groundtruth=False)
    add_config(parser, "the node")
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint of a neighbour, e.g. tcp/10.0.0.2:7447 (repeatable)",
    )
    parser.add_argument(
        "--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config as the base (TLS, access control, ...)"
    )
    parser.add_argument(
        "--keys",
        metavar="DIR",
        help="the team's keys: DIR/<robot>.key (this robot's private key, mode 0600) and DIR/<peer>.pub for every "
        "neighbour; every message is signed and checked (see docs/distributed.md)",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="run without --keys: unauthenticated, any peer on the network can speak for any robot",
    )
    parser.add_argument("--scouting", action="store_true", help="enable Zenoh multicast scouting (off by default)")
    parser.add_argument("--team", help="key-expression namespace motlee/<team>/... (default: the scenario's name)")
    parser.add_argument(
        "--generation",
        type=int,
        default=0,
        metavar="N",
        help="restart number: N >= 1 rejoins the running team with track ids <robot>~N.*",
    )
    parser.add_argument(
        "--startup-timeout",
        type=non_negative_float,
        default=30.0,
        metavar="SECONDS",
        help="wait this long for the neighbours at startup",
    )
    parser.add_argument(
        "--join-timeout",
        type=non_negative_float,
        default=30.0,
        metavar="SECONDS",
        help="a restarted node waits this long to hear the team",
    )
    add_lenient(parser)
    add_fault_arguments(parser)
    parser.add_argument(
        "--partition",
        action="append",
        default=[],
        metavar="PEER:START:END",
        help="lose every message from PEER stamped START-END s after the first frame",
    )
    parser.add_argument(
        "--crash-at",
        type=non_negative_float,
        metavar="SECONDS",
        help="kill this process (SIGKILL) at this time of the log",
    )
    add_json(parser, "the run's statistics")
    parser.set_defaults(func=run)


def _terminate(signum, frame):
    raise SystemExit(128 + signum)


def run(args: argparse.Namespace) -> int:
    import json

    from ..runtime.faults import parse_partition
    from ..runtime.node import NodeOptions, run_node
    from ..transport.zenoh import ZenohSettings

    signal.signal(signal.SIGTERM, _terminate)  # so that the output and the session are closed
    faults = fault_config(args, tuple(parse_partition(p) for p in args.partition))
    options = NodeOptions(
        robot=args.robot,
        log=args.log,
        output=args.output,
        method=args.method,
        config=args.config,
        generation=args.generation,
        zenoh=ZenohSettings(
            listen=tuple(args.listen),
            connect=tuple(args.connect),
            multicast_scouting=args.scouting,
            config_file=args.zenoh_config,
            team=args.team,
            keys=args.keys,
            insecure=args.insecure,
        ),
        faults=faults,
        pace=args.pace,
        startup_timeout=args.startup_timeout,
        join_timeout=args.join_timeout,
        crash_at=args.crash_at,
        lenient=args.lenient,
    )
    result = run_node(options)
    if args.json:
        print(json.dumps(result.to_dict(), indent=1))
    else:
        print(
            f"{result.robot} (generation {result.generation}): {result.frames} frames in {result.wall_time:.1f} s; "
            f"sent {sum(result.bytes_sent.values())} bytes ({result.bytes_per_second:.0f} B/s of log); "
            f"late {sum(result.late.values())}, deadline misses {sum(result.deadline_misses.values())}, "
            f"rejected {sum(result.transport_rejected.values()) + sum(result.peer_rejected.values())} "
            f"-> {result.output}"
        )
    for reason, count in {**result.transport_rejected, **result.peer_rejected}.items():
        print(f"  rejected {count} incoming messages: {reason}", file=sys.stderr)
    for neighbor, count in result.isolations.items():
        print(f"  isolated {neighbor} {count} times for bad data", file=sys.stderr)
    return 0
