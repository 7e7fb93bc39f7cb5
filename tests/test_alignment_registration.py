"""Point registration: weighted Arun, ICP mutual correspondences, association-free relocalisation."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.alignment.registration import icp_mutual_correspondences, mutual_pairs, weighted_arun
from motlee_graph.alignment.relocalization import (
    ConcurrentWindow,
    candidate_pairs,
    concurrent_support,
    inlier_pairs,
    ransac_concurrent,
)
from motlee_graph.geometry import rotation, transform_points


def _pose_error(a: gtsam.Pose2, b: gtsam.Pose2) -> np.ndarray:
    return np.abs(gtsam.Pose2.Logmap(a.between(b)))


@pytest.mark.parametrize("seed", range(5))
def test_weighted_arun_recovers_an_exact_transform(seed):
    rng = np.random.default_rng(seed)
    truth = gtsam.Pose2(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi))
    source = rng.uniform(-4, 4, (12, 2))
    weights = rng.uniform(0.1, 5.0, 12)
    estimate = weighted_arun(source, transform_points(truth, source), weights)
    assert _pose_error(estimate, truth).max() < 1e-10


def test_weighted_arun_weights_pull_towards_heavy_pairs():
    rng = np.random.default_rng(3)
    truth = gtsam.Pose2(1.0, -2.0, 0.4)
    source = rng.uniform(-4, 4, (10, 2))
    target = transform_points(truth, source)
    target[0] += [3.0, -3.0]  # one corrupted pair
    light = weighted_arun(source, target, np.r_[1e-6, np.ones(9)])
    heavy = weighted_arun(source, target, np.r_[1.0, np.ones(9)])
    assert _pose_error(light, truth).max() < 1e-4
    assert _pose_error(heavy, truth).max() > 0.05


def test_weighted_arun_never_returns_a_reflection():
    """Collinear points: H has rank one and the unconstrained orthogonal fit may be a reflection."""
    truth = gtsam.Pose2(0.5, 1.0, 2.5)
    source = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.5, 0.0]])
    estimate = weighted_arun(source, transform_points(truth, source))
    assert np.allclose(transform_points(estimate, source), transform_points(truth, source), atol=1e-10)
    rot = estimate.rotation().matrix()
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_weighted_arun_reflected_targets_give_a_rotation():
    """A mirror-image target set has no rotation that fits; the result must still be a proper rotation."""
    source = np.array([[1.0, 0.0], [0.0, 2.0], [-1.0, 0.5], [0.3, -1.2]])
    mirrored = source * np.array([1.0, -1.0])
    estimate = weighted_arun(source, mirrored)
    assert np.linalg.det(estimate.rotation().matrix()) == pytest.approx(1.0)
    # Umeyama's fix: the fit is the best rotation, so no proper rotation does better on this data.
    best = np.sum((transform_points(estimate, source) - mirrored) ** 2)
    for theta in np.linspace(-np.pi, np.pi, 721):
        rot = rotation(theta)
        t = mirrored.mean(axis=0) - rot @ source.mean(axis=0)  # the best translation for this rotation
        assert np.sum((source @ rot.T + t - mirrored) ** 2) >= best - 1e-9


def test_weighted_arun_rejects_bad_input():
    with pytest.raises(ValueError, match="at least two"):
        weighted_arun(np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="weights"):
        weighted_arun(np.eye(2), np.eye(2), np.array([-1.0, 1.0]))
    with pytest.raises(ValueError, match="source points"):
        weighted_arun(np.zeros((3, 2)), np.zeros((2, 2)))


def test_mutual_pairs_are_mutual_and_within_distance():
    source = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    target = np.array([[0.1, 0.0], [9.0, 9.0]])
    pairs = mutual_pairs(source, target, gtsam.Pose2(), 1.0)
    assert pairs == [(0, 0)]  # source 1 is also near target 0, but target 0's nearest is source 0


def test_icp_refines_a_perturbed_seed_to_the_true_map_alignment():
    rng = np.random.default_rng(7)
    truth = gtsam.Pose2(2.0, -1.0, 0.3)
    landmarks = rng.uniform(-5, 5, (12, 2))
    source = landmarks + rng.normal(0, 0.02, landmarks.shape)
    target = transform_points(truth, landmarks) + rng.normal(0, 0.02, landmarks.shape)
    seed = truth.compose(gtsam.Pose2(0.3, -0.2, 0.04))
    refined, pairs = icp_mutual_correspondences(source, target, seed, 1.0)
    assert _pose_error(refined, truth)[:2].max() < 0.05
    assert _pose_error(refined, truth)[2] < np.radians(1.0)
    assert sorted(pairs) == [(i, i) for i in range(12)]


def test_ransac_finds_the_alignment_of_concurrent_detections_without_associations():
    """Two robots see the same three walkers plus clutter; T is found from co-timed sets alone."""
    rng = np.random.default_rng(11)
    truth = gtsam.Pose2(-3.0, 2.0, 1.2)
    start = rng.uniform(-4, 4, (3, 2))
    velocity = rng.normal(0, 1.0, (3, 2))
    frames = []
    for k in range(60):
        people = start + velocity * 0.1 * k
        own = people + rng.normal(0, 0.05, people.shape)
        theirs = transform_points(truth, people) + rng.normal(0, 0.05, people.shape)
        own = np.vstack([own, rng.uniform(-5, 5, (1, 2))])  # one clutter point each side
        theirs = np.vstack([theirs, rng.uniform(-5, 5, (1, 2))])
        frames.append((rng.permutation(own), rng.permutation(theirs)))
    best = ransac_concurrent(frames, 0.4, 300, np.random.default_rng(0))
    assert best is not None
    assert _pose_error(best.transform, truth)[:2].max() < 0.05
    assert _pose_error(best.transform, truth)[2] < np.radians(1.0)
    assert best.support >= 150  # three people over 60 frames, most of them agreeing
    assert best.simultaneous >= 50
    wrong = concurrent_support(frames, truth.compose(gtsam.Pose2(2.0, 0.0, 0.5)), 0.4)
    assert wrong.support < best.support / 5


def test_ransac_needs_candidates():
    assert ransac_concurrent([(np.zeros((0, 2)), np.zeros((1, 2)))], 0.4, 10, np.random.default_rng(0)) is None


def _per_stamp_mutual_nearest(frames, transform, threshold):
    """Brute-force oracle for inlier_pairs: mutual nearest neighbours, stamp by stamp."""
    sources, targets, simultaneous = [], [], 0
    for a, b in frames:
        if not len(a) or not len(b):
            continue
        moved = transform_points(transform, a)
        d = np.linalg.norm(moved[:, None, :] - b[None, :, :], axis=2)
        rows = [i for i in range(len(a)) if d[:, d[i].argmin()].argmin() == i and d[i].min() <= threshold]
        sources += [a[i] for i in rows]
        targets += [b[d[i].argmin()] for i in rows]
        simultaneous += len(rows) >= 2
    return np.array(sources).reshape(-1, 2), np.array(targets).reshape(-1, 2), simultaneous


def test_inlier_pairs_are_the_mutual_nearest_neighbours_of_each_stamp():
    rng = np.random.default_rng(5)
    truth = gtsam.Pose2(1.0, -2.0, 0.4)
    frames = []
    for _ in range(40):
        people = rng.uniform(-3, 3, (int(rng.integers(0, 5)), 2))
        theirs = transform_points(truth, people) + rng.normal(0, 0.2, people.shape)
        theirs = np.vstack([theirs, rng.uniform(-3, 3, (int(rng.integers(0, 3)), 2))])
        frames.append((people, rng.permutation(theirs)))
    frames.append((np.ones((2, 2)), np.ones((2, 2))))  # exact ties: each point takes the lower index
    for transform in (truth, truth.compose(gtsam.Pose2(0.3, 0.0, 0.05)), gtsam.Pose2()):
        a, b, simultaneous = inlier_pairs(frames, transform, 0.4)
        ref_a, ref_b, ref_simultaneous = _per_stamp_mutual_nearest(frames, transform, 0.4)
        np.testing.assert_array_equal(a, ref_a)
        np.testing.assert_array_equal(b, ref_b)
        assert simultaneous == ref_simultaneous
    assert len(inlier_pairs(frames, truth, 0.4)[0]) > 40  # the check above is not vacuous


def test_batch_supports_equal_one_at_a_time():
    rng = np.random.default_rng(6)
    frames = [(rng.uniform(-4, 4, (3, 2)), rng.uniform(-4, 4, (4, 2))) for _ in range(30)]
    pairs = candidate_pairs(frames)
    poses = [gtsam.Pose2(*rng.normal(0, 1.0, 3)) for _ in range(50)] + [gtsam.Pose2()]
    rotations = np.array([pose.rotation().matrix() for pose in poses])
    translations = np.array([[pose.x(), pose.y()] for pose in poses])
    batch = pairs.supports(rotations, translations, 1.0)
    assert list(batch) == [pairs.support(pose, 1.0) for pose in poses]

    def brute_force(pose):  # pairs within 1 m at their stamp, each point counted once, min over the two sides
        close = [
            (t, i, j)
            for t, (a, b) in enumerate(frames)
            for i, p in enumerate(transform_points(pose, a))
            for j, q in enumerate(b)
            if np.linalg.norm(p - q) <= 1.0
        ]
        return min(len({(t, i) for t, i, _ in close}), len({(t, j) for t, _, j in close}))

    assert list(batch) == [brute_force(pose) for pose in poses]
    assert batch.max() > 0


def _same_pairs(got, expected):
    for field in ("a", "b", "a_id", "b_id", "stamp_id", "n_a", "n_b"):
        np.testing.assert_array_equal(getattr(got, field), getattr(expected, field), err_msg=field)
    assert (got.na, got.nb, got.possible) == (expected.na, expected.nb, expected.possible)


def test_the_sliding_window_keeps_the_same_pairs_as_building_them_afresh():
    """Frames arrive at 10 Hz with 0-4 points a side and expire after 3 s; the pairs are read at random
    moments (sometimes after several frames, sometimes after more frames than the window holds), and with
    and without a cut-off stamp."""
    rng = np.random.default_rng(8)
    window = ConcurrentWindow(3.0)
    stamps, frames = [], []
    reads = 0
    for k in range(200):
        stamp = 0.1 * k + (5.0 if k >= 120 else 0.0)  # a 5 s gap empties the window
        frame = (rng.uniform(-5, 5, (rng.integers(0, 5), 2)), rng.uniform(-5, 5, (rng.integers(0, 5), 2)))
        window.append(stamp, *frame)
        stamps.append(stamp)
        frames.append(frame)
        if rng.random() < 0.3:
            kept = [f for t, f in zip(stamps, frames, strict=True) if t >= stamp - 3.0]
            assert len(window) == len(kept)
            _same_pairs(window.pairs(), candidate_pairs(kept))
            after = stamp - rng.uniform(0, 3.5)
            later = [f for t, f in zip(stamps, frames, strict=True) if t >= stamp - 3.0 and t > after]
            _same_pairs(window.pairs(after), candidate_pairs(later))
            assert list(window.pairs(after).n_a) == [len(a) for a, _ in later]
            reads += 1
    assert reads > 40 and window.pairs().stamps > 20  # the checks above ran on full windows
