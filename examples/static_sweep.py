"""The MOTLEE paper's static experiment (its figures 3 and 4): tracking as the initial frame alignment worsens.

Four robots stand on the walls of a 10 x 10 m room facing inwards while five people walk about (the
simulator's `static` preset, 120 s). Nothing drifts, so every alignment error comes from the start: each
robot's belief of its pose in the shared frame is perturbed by a random error, translation sigma_t and
heading sigma_theta = 8.12 degrees per metre of sigma_t (the paper's ratio: that heading error moves an
object 7 m away by 1 m). At each sigma_t the same recording is replayed with 5 draws of that error.

Methods: `none` (keep the wrong initial alignment), `arun` (the paper's realignment with its reactive
gate), `arun-noreactive` (the same with a fixed gate), `graph` (ours) and `groundtruth` (the upper bound).
The scene has six cones as well as the people; `arun` follows the paper's rule (tracks once eta >= tau_eta
concurrent detections, else the landmark maps), `graph` uses both, and its association-free relocalisation.

Outputs: docs/figures/static_mota.png (team MOTA against sigma_t, with reference lines at 0.5 and 0),
docs/figures/static_counts.png (FP, FN and IDSW against sigma_t), docs/results/static_sweep.md (the table)
and .json. Run: `.venv/bin/python examples/static_sweep.py [--quick]` (about 20 minutes on 2 cores;
--quick: 3 levels, 2 draws).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from frontends.simulator import simulate
from motlee_graph.experiments import RunSpec, sweep
from motlee_graph.visualization.plots import plot_counts_vs_parameter, plot_mota_vs_parameter

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("none", "arun", "arun-noreactive", "graph", "groundtruth")
LEVELS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)
DRAWS = 5
SEED = 0  # the recording (the same world at every level)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 levels x 2 draws, for a smoke run")
    parser.add_argument("--jobs", type=int, default=None, help="parallel replays (default: all cores)")
    args = parser.parse_args()
    levels, draws = ((0.0, 1.0, 2.0), 2) if args.quick else (LEVELS, DRAWS)
    figures = ROOT / "docs" / "figures"
    results = ROOT / "docs" / "results"
    figures.mkdir(parents=True, exist_ok=True)
    results.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        specs = []
        for sigma in levels:
            for draw in range(1 if sigma == 0 else draws):  # every draw of a zero error is the same
                log = Path(tmp) / f"static_{sigma}_{draw}.mcap"
                simulate("static", SEED, log, init_error_t=sigma, init_error_sample=draw, validate=False)
                for method in METHODS:
                    if method == "groundtruth" and draw:  # ground truth ignores the initial alignment
                        continue
                    specs.append(RunSpec(f"sigma_t={sigma}", log, method, params={"sigma_t": sigma}))
        print(f"{len(specs)} replays ...", flush=True)
        result = sweep(specs, jobs=args.jobs, progress=True)
    suffix = "_quick" if args.quick else ""
    plot_mota_vs_parameter(
        result, figures / f"static_mota{suffix}.png", title="Static scene: team MOTA vs initial error"
    )
    plot_counts_vs_parameter(result, figures / f"static_counts{suffix}.png", title="Static scene: FP, FN, IDSW")
    table = result.to_markdown()
    (results / f"static_sweep{suffix}.md").write_text(
        f"Static scene, seed {SEED}, sigma_t in {list(levels)} m, {draws} draws per level; team metrics.\n\n{table}"
    )
    (results / f"static_sweep{suffix}.json").write_text(json.dumps(result.to_dict(), indent=1))
    print(result.format_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
