"""The MOTLEE paper's mobile experiment (its figures 5 and 6): three robots circling, four people, drifting odometry.

Each robot drives circles in its own part of a 10 x 10 m room; its odometry drifts (noise proportional to
distance and turning, plus a gyro bias), so after four minutes the robots' local frames disagree by more
than half a metre and ten degrees. Twelve cones are the static landmarks. The people's motion is taken from
real ETH/UCY pedestrian trajectories (the simulator's `mobile` preset).

Methods: `none` (the initial alignment, never corrected), `arun` (the paper: ICP between landmark maps and
weighted Arun's method, with its heuristic covariance), `graph-nocov` (our smoother's estimates without
feeding Sigma_i^j back into the tracker), `graph` (ours), `groundtruth` (the upper bound).

Outputs, in docs/figures/: mobile_window_mota.png (10 s sliding-window MOTA over time),
mobile_alignment_error.png (heading and translation error over time), mobile_error_histogram.png,
mobile_nees.png (NEES over time with its chi-square band); and docs/results/mobile_experiment.md with the
table for the bundled log and for seeds 0-4. Run: `.venv/bin/python examples/mobile_experiment.py [--seeds N]`
(about 10 minutes on 2 cores with the default 5 seeds).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from frontends.simulator import simulate_seeds
from motlee_graph.experiments import compare
from motlee_graph.visualization.plots import (
    plot_alignment_errors,
    plot_alignment_histogram,
    plot_nees,
    plot_window_mota,
)

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("none", "arun", "graph-nocov", "graph", "groundtruth")
ALIGNED = ("arun", "graph-nocov", "graph")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="simulated recordings for the summary (default 5)")
    parser.add_argument("--jobs", type=int, default=None, help="parallel replays (default: all cores)")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    figures = ROOT / "docs" / "figures"
    results = ROOT / "docs" / "results"
    figures.mkdir(parents=True, exist_ok=True)
    results.mkdir(parents=True, exist_ok=True)
    bundled = ROOT / "data" / "mobile.mcap"

    print("The bundled log (seed 0), every method ...", flush=True)
    single = compare([bundled], METHODS, jobs=args.jobs, progress=True)
    plot_window_mota(single, figures / "mobile_window_mota.png", title="Mobile: 10 s sliding-window MOTA")
    aligned = {m: single.run(bundled, m).evaluation for m in ALIGNED}
    plot_alignment_errors(aligned, figures / "mobile_alignment_error.png", title="Mobile: alignment error")
    plot_alignment_histogram(aligned, figures / "mobile_error_histogram.png", title="Mobile: alignment errors")
    plot_nees({m: aligned[m] for m in ("arun", "graph")}, figures / "mobile_nees.png", title="Mobile: NEES of T_i^j")

    print(f"Seeds 0-{args.seeds - 1}, arun / graph / groundtruth ...", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        logs = simulate_seeds("mobile", args.seeds, tmp)
        seeds = compare(logs, ("arun", "graph", "groundtruth"), jobs=args.jobs, progress=True)
    text = (
        "## The bundled log (`data/mobile.mcap`, seed 0)\n\n"
        + single.to_markdown()
        + f"\n\n## Seeds 0-{args.seeds - 1} (mean and median over the seeds)\n\n"
        + seeds.to_markdown()
    )
    (results / "mobile_experiment.md").write_text(text)
    (results / "mobile_experiment.json").write_text(
        json.dumps({"bundled": single.to_dict(), "seeds": seeds.to_dict()}, indent=1)
    )
    print(single.format_table())
    print(seeds.format_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
