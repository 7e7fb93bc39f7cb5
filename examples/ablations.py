"""Ablations of our design choices on the mobile preset (seeds 0-4): what each one buys, measured.

Every row replays the same five simulated recordings with `graph` and one setting changed from the defaults:

- `attach=newest`: every correspondence constrains the newest state T_i^j(t_k), as in a one-shot fit,
  instead of the state of the period in which it was observed (issue 4 asks whether placing factors in
  time helps);
- `graph-nocov`: the same estimates, but Sigma_i^j is not fed back into the tracker (tail to tail);
- `static only` / `dynamic only`: landmark (cone) pairs or co-visible object pairs alone;
- `own pose: full`: the paper's literal head-to-tail transform with the whole odometry covariance Sigma_i,
  instead of the drift of the local frame over the last 2 s (`recent`, our default);
- `no report limit`: coasting tracks are reported however uncertain they become.

Output: docs/results/ablations.md (+ .json). Run: `.venv/bin/python examples/ablations.py [--seeds N]`
(about 10 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from frontends.simulator import simulate_seeds
from motlee_graph.experiments import RunSpec, sweep

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = {
    "default": ("graph", {}),
    "attach=newest": ("graph", {"alignment": {"graph": {"attach": "newest"}}}),
    "graph-nocov": ("graph-nocov", {}),
    "static only": ("graph", {"alignment": {"graph": {"use_dynamic": False}}}),
    "dynamic only": ("graph", {"alignment": {"graph": {"use_static": False}}}),
    "own pose: full": ("graph", {"tracker": {"own_pose_uncertainty": "full"}}),
    "no report limit": ("graph", {"tracker": {"report_max_coast_std": None}}),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="simulated recordings (default 5)")
    parser.add_argument("--jobs", type=int, default=None, help="parallel replays (default: all cores)")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    results = ROOT / "docs" / "results"
    results.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        logs = simulate_seeds("mobile", args.seeds, tmp)
        specs = [RunSpec(label, log, method, config) for label, (method, config) in VARIANTS.items() for log in logs]
        print(f"{len(specs)} replays ...", flush=True)
        result = sweep(specs, jobs=args.jobs, progress=True)
    settings = "\n".join(f"- `{label}`: method `{m}`, config `{json.dumps(c)}`" for label, (m, c) in VARIANTS.items())
    (results / "ablations.md").write_text(
        f"Mobile preset, seeds 0-{args.seeds - 1}; one setting changed per row:\n\n{settings}\n\n"
        + result.to_markdown()
    )
    (results / "ablations.json").write_text(json.dumps(result.to_dict(), indent=1))
    print(result.format_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
