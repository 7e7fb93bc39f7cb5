"""Benchmark: the GTSAM alignment smoother's update per neighbour pair per period, and replay wall time.

Replays the bundled logs with `graph` and reads each aligner's own timers (`GraphAligner.stats`), per ordered
pair: the periodic update (new state, random-walk factor, pending correspondences, the relocalisation check,
the iSAM2 update and the marginal covariance), and all the aligner's work per period (that plus turning every
frame's correspondences and every map share, with its ICP, into factors). The target applies to the latter.
Also reports the whole replay's wall time against the log's duration (real-time factor; all robots in one process).

open3d is imported before any replay: the library imports it lazily, on the first ICP, and that one-off import
(about 0.5 s) would otherwise be charged to whichever pair runs ICP first.

Target (issue 4): <= 2 ms per pair per period. Prints a markdown table; exits 1 when it is missed.
Usage: `.venv/bin/python benchmarks/smoother_speed.py [LOG.mcap ...]`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from motlee_graph.replay import replay

ROOT = Path(__file__).resolve().parent.parent
TARGET_MS = 2.0


def measure(log: Path) -> dict:
    import open3d  # noqa: F401  (see the module docstring)

    holder = {}

    def keep(stamp, outputs, robots):
        holder["robots"] = robots

    result = replay(log, "graph", None, on_frame=keep)
    per_update, per_period = [], []
    for robot in holder["robots"].values():
        for aligner in robot.aligners.values():
            if aligner.stats.updates:
                per_update.append(aligner.stats.update_seconds / aligner.stats.updates * 1e3)
                per_period.append(aligner.stats.work_seconds / aligner.stats.updates * 1e3)
    return {
        "log": log.name,
        "pairs": len(per_update),
        "update_ms": float(np.mean(per_update)),
        "mean_ms": float(np.mean(per_period)),
        "max_ms": float(np.max(per_period)),
        "wall": result.wall_time,
        "duration": result.log_duration,
    }


def main() -> int:
    logs = [Path(a) for a in sys.argv[1:]] or [ROOT / "data" / "mobile.mcap", ROOT / "data" / "static.mcap"]
    print(
        "| log | pairs | smoother update per pair per period [ms] | all aligner work per pair per period [ms] "
        "| ... slowest pair [ms] | replay wall [s] | log [s] | real time |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    failed = False
    for log in logs:
        m = measure(log)
        failed |= m["max_ms"] > TARGET_MS
        print(
            f"| {m['log']} | {m['pairs']} | {m['update_ms']:.2f} | {m['mean_ms']:.2f} | {m['max_ms']:.2f} | "
            f"{m['wall']:.1f} | "
            f"{m['duration']:.0f} | {m['duration'] / m['wall']:.1f}x |",
            flush=True,
        )
    print(f"\ntarget: <= {TARGET_MS} ms per pair per period: {'MISSED' if failed else 'met'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
