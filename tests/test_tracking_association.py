"""Local data association: ranking by likelihood inside the Mahalanobis gate.

A detection 0.45 m from a well-known track and 0.55 m from a very uncertain one is the well-known track's by
likelihood, but the uncertain one's by squared Mahalanobis distance alone (d^2 = 4.05 against 0.30).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker
from motlee_graph.tracking.association import chi2_gate, likelihood_costs, mahalanobis_squared

R = np.eye(2) * 0.01


def two_track_tracker(association_cost: str) -> KCFTracker:
    tracker = KCFTracker("alpha", TrackerConfig(own_pose_uncertainty="none", association_cost=association_cost))
    covariances = np.zeros((2, 4, 4))
    covariances[0] = np.diag([0.04, 0.04, 0.1, 0.1])  # well known
    covariances[1] = np.diag([1.0, 1.0, 0.1, 0.1])  # very uncertain
    tracker.bank.append(
        ["alpha.0", "alpha.1"],
        np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]),
        covariances,
        hits=np.array([5, 5]),
        staleness=np.array([0, 0]),
        confirmed=np.array([True, True]),
        established=np.array([True, True]),
        created=0.0,
    )
    return tracker


@pytest.mark.parametrize(("association_cost", "winner"), [("likelihood", "alpha.0"), ("mahalanobis", "alpha.1")])
def test_likelihood_gives_the_detection_to_the_track_that_explains_it_best(association_cost, winner):
    tracker = two_track_tracker(association_cost)
    tracker.begin_frame(0.0, gtsam.Pose2(), np.zeros((3, 3)), [Detection("person", np.array([0.45, 0.0]), R)])
    tracker.fuse([])
    staleness = dict(zip(tracker.bank.ids, tracker.bank.staleness, strict=True))
    assert staleness[winner] == 0
    assert [track_id for track_id, s in staleness.items() if s == 0] == [winner]


def test_likelihood_costs_are_shifted_log_likelihoods_inside_the_gate():
    points = np.array([[0.45, 0.0], [30.0, 0.0]])
    positions = np.array([[0.0, 0.0], [1.0, 0.0]])
    predicted = np.array([np.eye(2) * 0.04, np.eye(2) * 1.0])
    d2 = mahalanobis_squared(points, np.stack([R, R]), positions, predicted)
    np.testing.assert_allclose(d2[0], [0.45**2 / 0.05, 0.55**2 / 1.01])
    innovation = R[None, None] + predicted[None]
    innovation = np.broadcast_to(innovation, (2, 2, 2, 2))
    costs = likelihood_costs(d2, innovation, chi2_gate(0.999))
    log_det = np.log([0.05**2, 1.01**2])
    np.testing.assert_allclose(costs[0], d2[0] + log_det - log_det.min())
    assert np.isinf(costs[1]).all()  # 30 m away: outside the gate
    assert costs[0, 0] < costs[0, 1]
