"""Sightings of the team's robots: where robot i places the others (:func:`team_positions`), and the test that a
detection of neighbour j is j's and not another robot's (:func:`sighted_with_confidence`, :class:`SightingPairs`)."""

import gtsam
import numpy as np
import pytest

from motlee_graph.alignment.correspondences import SightingPairs, sighted_with_confidence, team_positions
from motlee_graph.alignment.graph import GraphStatistics
from motlee_graph.alignment.smoother import AlignmentSmoother
from motlee_graph.config import SmootherConfig
from motlee_graph.io.messages import Pose
from motlee_graph.types import AlignmentEstimate, TeamPositions


def _estimate(transform: gtsam.Pose2, covariance) -> AlignmentEstimate:
    return AlignmentEstimate(0.0, transform, covariance, covariance)


def test_team_positions_propagate_the_alignment_covariance_like_a_numerical_derivative():
    transform = gtsam.Pose2(1.5, -2.0, 0.7)
    covariance = np.diag([0.04, 0.09, 0.01])
    pose = Pose(3.0, 1.0, 0.2)
    team = team_positions({"r3": _estimate(transform, covariance)}, {"r3": pose})
    p = np.array([pose.x, pose.y])
    np.testing.assert_allclose(team.points[0], transform.transformTo(p))
    # d(inv(T Exp(xi)) p)/d(xi), numerically
    step, jac = 1e-6, np.zeros((2, 3))
    for k in range(3):
        xi = np.zeros(3)
        xi[k] = step
        plus = transform.compose(gtsam.Pose2.Expmap(xi)).transformTo(p)
        minus = transform.compose(gtsam.Pose2.Expmap(-xi)).transformTo(p)
        jac[:, k] = (plus - minus) / (2 * step)
    np.testing.assert_allclose(team.covariances[0], jac @ covariance @ jac.T, atol=1e-8)


def test_team_positions_leave_out_robots_without_a_pose_and_the_neighbour_itself():
    estimates = {n: _estimate(gtsam.Pose2(), np.eye(3) * 0.01) for n in ("r2", "r3", "r4")}
    team = team_positions(estimates, {"r2": Pose(0, 0, 0), "r4": Pose(1, 0, 0)})
    assert team.names == ("r2", "r4")
    assert team.without("r2").names == ("r4",)
    assert team.without("r9") is team


def test_confidence_falls_to_one_half_when_another_robot_is_predicted_at_the_same_place():
    noise, target = np.eye(2) * 0.01, np.array([2.0, 0.0])
    point = target + 0.05
    near = TeamPositions(("r3",), target[None], (np.eye(2) * 0.0)[None])
    far = TeamPositions(("r3",), np.array([[8.0, 0.0]]), np.zeros((1, 2, 2)))
    unknown = TeamPositions(("r3",), target[None] + 3.0, (np.eye(2) * 100.0)[None])
    zero = np.zeros((2, 2))
    assert sighted_with_confidence(point, noise, target, zero, near) == pytest.approx(0.5)
    assert sighted_with_confidence(point, noise, target, zero, far) > 0.999999
    assert 0.99 < sighted_with_confidence(point, noise, target, zero, unknown) < 0.9999
    assert sighted_with_confidence(point, noise, target, zero, TeamPositions()) == 1.0


def _sighting_pairs(confidence):
    stats = GraphStatistics()
    smoother = AlignmentSmoother(SmootherConfig(), gtsam.Pose2(), stats, "r1->r2")
    smoother.start(0.0, gtsam.Pose2(), np.zeros((3, 3)))
    return SightingPairs(smoother, confidence)


@pytest.mark.parametrize(
    ("third_robot_at", "confidence", "kept"),
    [
        ((4.0, 0.1), 0.99, 0),  # r3 stands next to where r2 should be: the detection may be either
        ((-4.0, 3.0), 0.99, 1),  # r3 is far away: the detection is r2's
        ((4.0, 0.1), None, 1),  # no test: the only detection in the gate pairs
    ],
)
def test_a_sighting_pairs_only_if_no_other_robot_of_the_team_may_have_been_seen(third_robot_at, confidence, kept):
    pairs = _sighting_pairs(confidence)
    noise = np.eye(2)[None] * 0.01
    team = TeamPositions(("r3",), np.array([third_robot_at]), np.eye(2)[None] * 0.01)
    # r1 at the origin sees one robot at (4, 0); r2 (identity alignment) says it is at (4, 0); r2 sees nothing
    pairs.observe(
        0.0, np.array([[4.0, 0.0]]), noise, np.zeros((0, 2)), np.zeros((0, 2, 2)), Pose(0, 0, 0), Pose(4, 0, 0), team
    )
    assert len(pairs.take().stamps) == kept


def test_the_neighbours_sighting_of_this_robot_is_tested_against_the_others_in_its_frame():
    pairs = _sighting_pairs(0.99)
    noise = np.eye(2)[None] * 0.01
    # X = T_r1^r2 moves r1's frame by (10, 0); r2 (at its origin) sees a robot at (3, 0), where X puts r1
    transform = gtsam.Pose2(10.0, 0.0, 0.0)
    pairs._smoother.transform = transform
    me = Pose(-7.0, 0.0, 0.0)  # r1 in its frame: (3, 0) in r2's
    seen = np.array([[3.0, 0.0]])
    crowded = TeamPositions(("r3",), np.array([[-7.0, 0.1]]), np.eye(2)[None] * 0.01)  # r3 beside r1
    pairs.observe(0.0, np.zeros((0, 2)), np.zeros((0, 2, 2)), seen, noise, me, Pose(0, 0, 0), crowded)
    assert len(pairs.take().stamps) == 0
    alone = TeamPositions(("r3",), np.array([[-20.0, 5.0]]), np.eye(2)[None] * 0.01)
    pairs.observe(0.0, np.zeros((0, 2)), np.zeros((0, 2, 2)), seen, noise, me, Pose(0, 0, 0), alone)
    taken = pairs.take()
    np.testing.assert_allclose(taken.neighbor, seen)
