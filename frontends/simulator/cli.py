"""``motlee-graph simulate``: write a simulated spec log from a scenario preset or YAML file."""

from __future__ import annotations

import argparse

from motlee_graph.cli.common import (
    add_command,
    add_output,
    add_quiet,
    non_negative_float,
    non_negative_int,
    positive_float,
)

from .config import preset_names


def register(subparsers) -> None:
    """Add the ``simulate`` command to the ``motlee-graph`` parser."""
    parser = add_command(
        subparsers,
        "simulate",
        help="simulate a scenario and write its log",
        description="Simulate robots with drifting odometry tracking pedestrians (real ETH/UCY trajectories) "
        "among static cones, and write a log (docs/log-format.md). The same scenario and seed give a "
        "byte-identical file.",
        examples=(
            "motlee-graph simulate --scenario static --seed 1 --output static-1.mcap",
            "motlee-graph simulate --scenario mobile --seed 2 --duration 60 --output mobile-2.mcap",
            "motlee-graph simulate --scenario static --init-error-t 1.0 --output static-err1.mcap",
        ),
    )
    parser.add_argument(
        "--scenario",
        default="mobile",
        help=f"a preset ({', '.join(preset_names())}) or a scenario YAML file (default: mobile)",
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="random seed, a non-negative integer (default: 0)"
    )
    add_output(parser, "the log to write (LOG.mcap)")
    parser.add_argument(
        "--init-error-t",
        type=non_negative_float,
        default=None,
        metavar="SIGMA",
        help="perturb initial_alignment: translation sigma [m], heading sigma 8.12 deg per metre (as in MOTLEE)",
    )
    parser.add_argument(
        "--init-error-sample",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="which draw of the initial-alignment error (default 0; the rest of the log does not change)",
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="SECONDS", help="override the duration [s]"
    )
    parser.add_argument(
        "--no-message-index",
        action="store_true",
        help="leave out the MCAP message index (about 16 bytes per message smaller; still read in time order)",
    )
    add_quiet(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .simulate import simulate

    result = simulate(
        args.scenario,
        args.seed,
        args.output,
        init_error_t=args.init_error_t,
        init_error_sample=args.init_error_sample,
        duration=args.duration,
        progress=not args.quiet,
        message_index=not args.no_message_index,
    )
    print(result.summary())
    return 0


# ---------------------------------------------------------------------------------------------- benchmark

QUICK = {"families": ["mobile", "static/sigma_t=1"], "seeds": 2, "duration": 20.0}
"""``--quick``: a tiny matrix (2 families x 2 seeds x 20 s) to check that everything runs, in a few minutes."""


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list, got nothing")
    return list(dict.fromkeys(names))


def register_benchmark(subparsers) -> None:
    """Add the ``benchmark`` command to the ``motlee-graph`` parser (one flat list of its options, in the order
    ``--help`` shows them, which is why it is long)."""
    from motlee_graph.cli.common import add_config, add_engine, add_json, add_methods, add_output_dir, positive_int
    from motlee_graph.experiments.benchmark import DEFAULT_METHODS

    from .benchmark import DEFAULT_DURATION, DEFAULT_FAMILIES, DEFAULT_SEEDS
    from .families import family_names

    parser = add_command(
        subparsers,
        "benchmark",
        help="run the scenario-family matrix (families x seeds x methods) and write per-family tables",
        description=(
            "Simulate every scenario family (docs/benchmark.md) for every seed (cached in DIR/logs by family, seed "
            "and content), replay every method on every log in parallel, score each run, and write per-family "
            "means of team MOTA, IDF1, ID switches, median alignment errors and NEES, and each method against "
            "arun and groundtruth log by log (paired differences with 95 % intervals): DIR/benchmark.md, "
            "DIR/benchmark.json, DIR/benchmark.png and the resolved settings DIR/benchmark.config.yaml; every "
            "run's output is kept in DIR/runs. With --logs, the matrix runs on the logs of a folder instead "
            "(one family per sub-folder)."
        ),
        examples=(
            "motlee-graph benchmark --output-dir out/benchmark",
            "motlee-graph benchmark --quick --output-dir out/quick",
            "motlee-graph benchmark --families static,crowd --seeds 3 --methods graph,arun --output-dir out/b",
            "motlee-graph benchmark --logs my_logs/ --output-dir out/mine",
        ),
    )
    parser.add_argument(
        "--families",
        type=_names,
        metavar="LIST",
        help=f"comma-separated families ({', '.join(family_names())}), FAMILY/VARIANT for one variant, or family "
        f"YAML files (default: {','.join(DEFAULT_FAMILIES)})",
    )
    parser.add_argument("--seeds", type=positive_int, metavar="N", help=f"seeds 0..N-1 (default {DEFAULT_SEEDS})")
    parser.add_argument(
        "--duration",
        type=positive_float,
        metavar="SECONDS",
        help=f"length of every log [s] (default {DEFAULT_DURATION:g})",
    )
    add_methods(parser, DEFAULT_METHODS)
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"a tiny matrix: {','.join(QUICK['families'])}, {QUICK['seeds']} seeds, {QUICK['duration']:g} s "
        "(options given explicitly still apply)",
    )
    parser.add_argument(
        "--logs", metavar="DIR", help="run on every *.mcap under DIR (family = sub-folder), no simulation"
    )
    add_config(parser, "every replay")
    parser.add_argument(
        "--jobs", type=positive_int, metavar="N", help="parallel processes (default: number of CPUs; 1 = serial)"
    )
    add_engine(parser)
    add_output_dir(parser, "where the logs, runs and tables go (default: out/benchmark)")
    add_json(parser, "the result")
    add_quiet(parser)
    parser.set_defaults(func=run_benchmark_command)


def _benchmark_logs(args: argparse.Namespace, out) -> tuple[tuple, dict]:
    """The matrix's logs (given with ``--logs``, or simulated into ``out/logs``) and the settings that made them."""
    from motlee_graph.experiments.benchmark import logs_from_directory

    from .benchmark import CACHE_VERSION, DEFAULT_DURATION, DEFAULT_FAMILIES, DEFAULT_SEEDS, draw_matrix, generate_logs

    if args.logs:
        return logs_from_directory(args.logs), {"logs": str(args.logs)}
    quick = QUICK if args.quick else {}
    families = args.families or quick.get("families") or list(DEFAULT_FAMILIES)
    seeds = args.seeds or quick.get("seeds") or DEFAULT_SEEDS
    duration = args.duration or quick.get("duration") or DEFAULT_DURATION
    drawn = draw_matrix(families, range(seeds), duration)
    generated = generate_logs(drawn, out / "logs", jobs=args.jobs, progress=not args.quiet)
    settings = {
        "families": list(dict.fromkeys(d.label for d in drawn)),
        "seeds": seeds,
        "duration": duration,
        "simulator": CACHE_VERSION,
        "logs_simulated": generated.simulated,
        "logs_reused": generated.reused,
    }
    return generated.logs, settings


def run_benchmark_command(args: argparse.Namespace) -> int:
    import json
    import shutil
    import sys
    from pathlib import Path

    from motlee_graph.cli.common import engine_from_args
    from motlee_graph.config import load_config
    from motlee_graph.experiments import EngineError, RunFailed
    from motlee_graph.experiments.benchmark import DEFAULT_METHODS, clear_outputs, run_benchmark, write_benchmark

    from .benchmark import SimulationFailed

    if args.logs and (args.families or args.seeds or args.duration or args.quick):
        print(
            "motlee-graph benchmark: --logs takes the logs as they are; drop --families/--seeds/--duration/--quick",
            file=sys.stderr,
        )
        return 2
    try:
        engine = engine_from_args(args)
    except ValueError as error:
        print(f"motlee-graph benchmark: {error}", file=sys.stderr)
        return 2
    load_config(args.config)  # a bad config fails here, before anything is simulated
    out = Path(args.output_dir or "out/benchmark")
    if engine is not None and engine.remote:  # the workers see the logs and runs on a shared filesystem
        out = out.absolute()
    clear_outputs(out)
    shutil.rmtree(out / "runs", ignore_errors=True)  # the runs of an earlier matrix, which this one replaces
    try:
        logs, settings = _benchmark_logs(args, out)
        result = run_benchmark(
            logs,
            args.methods or list(DEFAULT_METHODS),
            args.config,
            jobs=args.jobs,
            progress=not args.quiet,
            out_dir=out / "runs",
            runner_options={"engine": engine},
        )
    except (SimulationFailed, RunFailed, EngineError) as error:
        print(f"motlee-graph benchmark: {error}", file=sys.stderr)
        return 1
    files = write_benchmark(result, out, config=args.config, settings=settings)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    else:
        print(result.to_markdown(), end="")
    notes = sys.stderr if args.json else sys.stdout  # with --json, stdout stays one JSON document
    print(f"tables -> {files.markdown}, {files.json}; plot -> {files.plot}; settings -> {files.config}", file=notes)
    return 0
