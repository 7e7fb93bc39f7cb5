"""Benchmark: KCF tracker time per robot per frame, as the team and the crowd grow.

Each robot runs the full per-frame pipeline of `KCFTracker` (predict, head-to-tail transform, GNN
association with the cascade, one TrackExchange per neighbour, fusion with consensus, track management)
on synthetic data: N robots spread over a square arena whose side grows with the crowd, all-to-all links,
M people walking with constant velocity and bouncing off the walls, detections with 0.1 m noise within 8 m
(probability 0.9). Every robot's odometry is its true pose, so all local frames coincide with the world and
the alignments are exact identities: the work measured is the tracker's alone.

Targets (issue 3): <= 0.5 ms at 3 robots / 4 people, <= 5 ms at 6 / 32. Prints a markdown table; exits 1
when a target is missed; each figure is the median of `--repeats` runs of the same workload.
Usage: `.venv/bin/python benchmarks/tracker_speed.py [--frames N] [--repeats R]`.
"""

from __future__ import annotations

import argparse
import time

import gtsam
import numpy as np

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker

SIZES = ((3, 4), (6, 32), (20, 100))
TARGETS_MS = {(3, 4): 0.5, (6, 32): 5.0}


def run(robots: int, people: int, frames: int, seed: int = 0, clock=time.perf_counter) -> float:
    """Milliseconds per robot per frame, timed with ``clock`` (wall time; ``time.process_time`` for CPU time,
    which a busy machine inflates less)."""
    rng = np.random.default_rng(seed)
    side = max(10.0, np.sqrt(people) * 5.0)
    poses = [gtsam.Pose2(*rng.uniform(-side / 2, side / 2, 2), rng.uniform(-np.pi, np.pi)) for _ in range(robots)]
    positions = rng.uniform(-side / 2, side / 2, (people, 2))
    velocities = rng.normal(0, 0.8, (people, 2))
    names = [f"r{i}" for i in range(robots)]
    trackers = {n: KCFTracker(n, TrackerConfig(own_pose_uncertainty="none")) for n in names}
    identity = gtsam.Pose2()
    cov = np.eye(2) * 0.01
    elapsed = 0.0
    for k in range(frames):
        positions += velocities * 0.1
        bounce = np.abs(positions) > side / 2
        velocities[bounce] *= -1
        positions = np.clip(positions, -side / 2, side / 2)
        detections = {}
        for n, pose in zip(names, poses, strict=True):
            local = np.array([pose.transformTo(p) for p in positions])
            seen = (np.linalg.norm(local, axis=1) < 8.0) & (rng.random(people) < 0.9)
            noisy = local[seen] + rng.normal(0, 0.1, (seen.sum(), 2))
            detections[n] = [Detection("person", z, cov) for z in noisy]
        stamp = 1000.0 + 0.1 * k
        tic = clock()
        for n, pose in zip(names, poses, strict=True):
            trackers[n].begin_frame(stamp, pose, np.zeros((3, 3)), detections[n])
        inbox = {n: [] for n in names}
        for n in names:
            for m in names:
                if n != m:
                    inbox[m].append(trackers[n].exchange_for(m, identity, None))
        for n in names:
            trackers[n].fuse(inbox[n])
        if k >= 20:  # leave out the start, while the tracks are created
            elapsed += clock() - tic
    return elapsed / ((frames - 20) * robots) * 1e3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5, help="report the median over this many runs")
    args = parser.parse_args()
    print("| robots | people | ms per robot per frame | target | |")
    print("|---:|---:|---:|---:|---|")
    failed = False
    for robots, people in SIZES:
        frames = args.frames if robots * people < 500 else max(60, args.frames // 4)
        ms = float(np.median([run(robots, people, frames) for _ in range(args.repeats)]))
        target = TARGETS_MS.get((robots, people))
        verdict = "" if target is None else ("met" if ms <= target else "MISSED")
        failed |= verdict == "MISSED"
        print(
            f"| {robots} | {people} | {ms:.3f} | {'' if target is None else f'<= {target}'} | {verdict} |", flush=True
        )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
