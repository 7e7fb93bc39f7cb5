"""A time gap in a log (the spec allows any stamps in time order): the frames it stands for age the tracks,
the smoother restarts after it instead of stepping through it, and every output stays representable."""

from __future__ import annotations

import dataclasses
import math
import time
import tracemalloc
from pathlib import Path

import gtsam
import numpy as np
import pytest

from motlee_graph.alignment.smoother import AlignmentSmoother, cap_covariance
from motlee_graph.config import SmootherConfig, TrackerConfig
from motlee_graph.io import LogReader, LogWriter, read_log
from motlee_graph.io.messages import Detection, Detections
from motlee_graph.replay import replay
from motlee_graph.tracking import KCFTracker
from motlee_graph.tracking.management import FrameClock

DATA = Path(__file__).resolve().parents[1] / "data"
IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))
DT = 0.1


def frame(tracker, stamp, points):
    tracker.begin_frame(
        stamp, IDENTITY, ZERO3, [Detection("person", np.array(p, float), np.eye(2) * 0.01) for p in points]
    )
    tracker.fuse([])


def test_the_clock_learns_the_period_and_counts_the_frames_a_gap_skips():
    clock = FrameClock()
    assert [clock.missed(DT) for _ in range(5)] == [0] * 5
    assert clock.period == pytest.approx(DT)
    assert clock.missed(0.13) == 0  # jitter is an ordinary step
    assert clock.missed(0.3) == 2  # two frames dropped
    assert clock.missed(100.0) == 999
    assert clock.missed(1e300) == 2**40 - 1  # bounded: the staleness stays an int64
    assert clock.period == pytest.approx(DT)  # gaps do not move the period


@pytest.mark.parametrize(("gap", "expected"), [(0.5, "confirmed"), (2.0, "lost"), (1e6, "deleted")])
def test_a_gap_ages_a_track_by_the_frames_it_stands_for(gap, expected):
    """coast_frames 10 (1 s at 10 Hz), kappa 300 (30 s): a track walking at 1 m/s across the gap."""
    cfg = TrackerConfig(own_pose_uncertainty="none")
    tracker = KCFTracker("alpha", cfg)
    for k in range(20):
        frame(tracker, k * DT, [[0.1 * k, 0.0]])
    (track_id,) = tracker.bank.ids
    frame(tracker, 19 * DT + gap, [])
    states = {"confirmed": bool(tracker.bank.confirmed.any()), "lost": bool(tracker.lost().any())}
    if expected == "deleted":
        assert tracker.bank.ids == [] and tracker.mappings == {}
    else:
        assert tracker.bank.ids == [track_id]
        assert states[expected]
        if expected == "lost":  # coasting with a velocity over 2 s would have put it 2 m on
            np.testing.assert_array_equal(tracker.bank.states[0, 2:], 0.0)
    covariances = tracker.bank.covariances
    assert np.isfinite(covariances).all() and (np.linalg.eigvalsh(covariances) > 0).all()


def test_cap_covariance_bounds_in_every_direction_and_keeps_what_is_within():
    bound = np.diag([100.0, 100.0, (math.pi / 2) ** 2])
    inside = np.diag([1.0, 2.0, 0.1])
    np.testing.assert_allclose(cap_covariance(inside, bound), inside, atol=1e-12)
    huge = np.array([[1e12, 1e11, 0.0], [1e11, 1e12, 0.0], [0.0, 0.0, 1e6]])
    capped = cap_covariance(huge, bound)
    assert np.linalg.eigvalsh(bound - capped).min() > -1e-9
    np.testing.assert_allclose(capped, bound, rtol=1e-6, atol=1e-9)


def test_the_smoother_restarts_after_a_gap_instead_of_stepping_through_it():
    stats = type("Stats", (), {"states": 0, "gap_restarts": 0, "restarts": 0})()
    smoother = AlignmentSmoother(SmootherConfig(), gtsam.Pose2(1.0, 2.0, 0.3), stats, "a->b")
    pose, covariance = gtsam.Pose2(), np.eye(3) * 1e-4
    smoother.start(0.0, pose, covariance)
    for stamp in (1.0, 2.0, 1e9):
        assert smoother.bridge_gap(stamp) == (stamp == 1e9)
        tic = time.perf_counter()
        while smoother.due(stamp):
            smoother.end_period(*smoother.begin_period(stamp, pose, covariance * (1 + stamp)))
        assert time.perf_counter() - tic < 5.0
    assert stats.gap_restarts == 1 and stats.states <= 5
    assert smoother.transform.equals(gtsam.Pose2(1.0, 2.0, 0.3), 1e-9)
    # the cap, then one period's random walk after it
    assert np.all(np.diag(smoother.covariance) < 1.001 * np.diag(smoother.unknown_prior_covariance))


def write_with_gap(log: Path, output: Path, seconds: float, after: float, gap: float) -> Path:
    """The first ``seconds`` of ``log`` with ``gap`` seconds added to every stamp from ``after`` on."""
    reader = LogReader(log)
    origin = None
    with LogWriter(output) as writer:
        writer.write(reader.scenario)
        for message in reader:
            origin = message.stamp if origin is None else origin
            if message.stamp >= origin + seconds - 1e-6:
                break
            shift = gap if message.stamp >= origin + after - 1e-6 else 0.0
            writer.write(dataclasses.replace(message, stamp=message.stamp + shift))
    return output


@pytest.mark.parametrize("method", ["none", "arun", "graph"])
def test_a_log_with_a_long_gap_replays_quickly_with_valid_outputs(tmp_path, method):
    log = write_with_gap(DATA / "mobile.mcap", tmp_path / "gap.mcap", seconds=6.0, after=3.0, gap=1e6)
    tic = time.perf_counter()
    result = replay(log, method, tmp_path / "out.mcap")
    assert time.perf_counter() - tic < 60.0  # the old smoother took one update per second of the gap
    assert result.frames == 60
    out = read_log(tmp_path / "out.mcap", groundtruth=False)
    after_gap = [f for f in out.frames if f.stamp > out.frames[0].stamp + 1e6]
    assert len(after_gap) == 30 and all(set(f.tracks) == set(result.robots) for f in after_gap)
    covariances = [np.asarray(t.covariance) for f in out.frames for m in f.tracks.values() for t in m.tracks]
    assert covariances and all(np.isfinite(c).all() for c in covariances)


def test_ten_thousand_detections_in_one_frame_replay_in_bounded_memory(tmp_path):
    """Each detection starts a tentative track: association and merging must not form every pair (the
    dense problems took 2.66 GB here)."""
    rng = np.random.default_rng(0)
    reader = LogReader(DATA / "mobile.mcap")
    log = tmp_path / "crowded.mcap"
    with LogWriter(log) as writer:
        writer.write(reader.scenario)
        origin = None
        for message in reader:
            origin = message.stamp if origin is None else origin
            k = round((message.stamp - origin) / DT)
            if k >= 8:
                break
            if isinstance(message, Detections) and message.robot == "r0" and k == 2:
                points = rng.uniform(-50, 50, (10_000, 2))
                crowd = tuple(Detection("person", p, np.eye(2) * 0.01) for p in points)
                message = dataclasses.replace(message, detections=crowd)
            writer.write(message)
    tracemalloc.start()
    try:
        result = replay(log, "graph", tmp_path / "out.mcap")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert result.frames == 8
    assert peak < 400e6, f"peak {peak / 1e6:.0f} MB"


def test_the_frame_period_is_re_estimated_every_tenth_step_also_once_the_window_is_full(monkeypatch):
    from motlee_graph.tracking import management

    calls = []
    real_median = management.np.median
    monkeypatch.setattr(management.np, "median", lambda values: calls.append(1) or real_median(values))
    clock = FrameClock(window=50, warmup=5)
    for _ in range(200):
        clock.missed(DT)
    assert clock.period == pytest.approx(DT)
    assert len(calls) == 1 + 200 // 10  # at the warmup, then every tenth step: not once a frame
    for _ in range(60):  # a faster log: the window holds only the new steps within 60 steps
        clock.missed(DT / 2)
    assert clock.period == pytest.approx(DT / 2)
