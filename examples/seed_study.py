"""How sure is a comparison of two methods? The mobile experiment over many seeds, method against method.

Five recordings (the issue's seeds 0-4) decide little when two methods are close: one person missed for a few
seconds on one log moves that log's MOTA by 0.001, and the per-log differences between `graph` and `arun`
spread by about that much. This script simulates the `mobile` preset for seeds FIRST .. FIRST+N-1, replays
`arun`, `graph` and `groundtruth` on each, and compares `graph` and `groundtruth` with `arun` log by log
(:func:`motlee_graph.experiments.paired_differences`): the mean difference, its standard error and 95 %
t interval, how many logs it is above or below, and the paired t-test. The pairing matters: a log that is
hard for one method is hard for the other, and the per-log differences vary much less than the MOTAs do.

Outputs: docs/results/mobile_seeds.md and .json (the comparison, with the paired differences of MOTA, IDF1,
the median alignment errors and NEES), docs/figures/mobile_seeds_paired.png (MOTA minus `arun`'s per seed).
Run: `.venv/bin/python examples/seed_study.py [--first-seed 0] [--seeds 20] [--log-dir DIR]`; about
30 minutes for 20 seeds on 2 cores (logs already in --log-dir, named mobile_<seed>.mcap, are reused).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from frontends.simulator import simulate_seeds
from motlee_graph.experiments import compare
from motlee_graph.visualization.plots import plot_paired_differences

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("arun", "graph", "groundtruth")
REFERENCE = "arun"
PAIRED = ("mota", "idf1", "translation_median", "heading_median_deg", "nees_mean")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=0, help="first simulator seed (default 0)")
    parser.add_argument("--seeds", type=int, default=20, help="number of seeds (default 20)")
    parser.add_argument("--log-dir", type=Path, help="keep the simulated logs here and reuse those already there")
    parser.add_argument("--jobs", type=int, default=None, help="parallel replays (default: all cores)")
    args = parser.parse_args()
    if args.seeds < 2:
        parser.error(f"--seeds must be >= 2 for a standard error, got {args.seeds}")
    if args.first_seed < 0:
        parser.error(f"--first-seed must be >= 0, got {args.first_seed}")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    figures, results = ROOT / "docs" / "figures", ROOT / "docs" / "results"
    figures.mkdir(parents=True, exist_ok=True)
    results.mkdir(parents=True, exist_ok=True)

    print(f"Seeds {seeds.start}-{seeds.stop - 1}: {', '.join(METHODS)} ...", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        directory = args.log_dir or Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        logs = simulate_seeds("mobile", len(seeds), directory, first=seeds.start, reuse=True)
        result = compare(logs, METHODS, jobs=args.jobs, progress=True)

    report = {"reference": REFERENCE, "paired_metrics": PAIRED}
    title = f"# The mobile preset over seeds {seeds.start}-{seeds.stop - 1}, each method against `{REFERENCE}`\n\n"
    (results / "mobile_seeds.md").write_text(title + result.to_markdown(**report))
    (results / "mobile_seeds.json").write_text(json.dumps(result.to_dict(**report), indent=1) + "\n")
    mota = list(result.paired(REFERENCE, ("mota",)))
    plot_paired_differences(
        mota,
        figures / "mobile_seeds_paired.png",
        names=[str(seed) for seed in seeds],
        xlabel="seed",
        title=f"Mobile, seeds {seeds.start}-{seeds.stop - 1}: team MOTA minus {REFERENCE}'s (mean, 95 % interval)",
    )
    print(result.format_table(**report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
