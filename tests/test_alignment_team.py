"""Joint team alignment (motlee_graph.alignment.team): the covariance of inverses and compositions against
sampling, covariance intersection's guarantees, the decision rules, and the wire and validation of shared
alignment entries."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.alignment.team import (
    Route,
    TeamAlignment,
    agree,
    compose,
    covariance_intersection,
    invert,
    team_estimate,
)
from motlee_graph.config import TeamConfig
from motlee_graph.io.messages import Pose
from motlee_graph.transport.messages import AlignmentEntry, MapShare
from motlee_graph.transport.validation import message_problem
from motlee_graph.transport.wire import WireFormatError, decode_message, encode_message
from motlee_graph.types import AlignmentEstimate

GATE = 16.27  # chi2.ppf(0.999, 3)


def _spd(rng, scale=1.0):
    a = rng.normal(size=(3, 3)) * scale
    return a @ a.T + np.eye(3) * 1e-3


def _samples(rng, transform, covariance, n):
    root = np.linalg.cholesky(covariance)
    return [transform.compose(gtsam.Pose2.Expmap(root @ rng.normal(size=3))) for _ in range(n)]


def _sample_covariance(mean, poses):
    xs = np.array([gtsam.Pose2.Logmap(mean.between(p)) for p in poses])
    return xs.T @ xs / len(xs)


def test_inverse_covariance_matches_sampling():
    rng = np.random.default_rng(1)
    transform = gtsam.Pose2(3.0, -2.0, 0.7)
    covariance = np.diag([0.01, 0.02, 0.0004])
    inverse, predicted = invert(transform, covariance)
    sampled = _sample_covariance(inverse, [p.inverse() for p in _samples(rng, transform, covariance, 20000)])
    np.testing.assert_allclose(sampled, predicted, atol=0.06 * np.abs(predicted).max())


def test_composition_covariance_matches_sampling():
    rng = np.random.default_rng(2)
    a, b = gtsam.Pose2(1.0, 2.0, -0.4), gtsam.Pose2(-4.0, 1.5, 1.1)
    cov_a, cov_b = np.diag([0.02, 0.01, 0.0009]), np.diag([0.01, 0.03, 0.0004])
    mean, predicted = compose(a, cov_a, b, cov_b)
    poses = [x.compose(y) for x, y in zip(_samples(rng, a, cov_a, 20000), _samples(rng, b, cov_b, 20000), strict=True)]
    sampled = _sample_covariance(mean, poses)
    np.testing.assert_allclose(sampled, predicted, atol=0.06 * np.abs(predicted).max())


def test_covariance_intersection_never_double_counts_and_picks_the_sure_one():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = Route(gtsam.Pose2(*rng.normal(size=3)), _spd(rng), "a")
        b = Route(a.transform.compose(gtsam.Pose2.Expmap(rng.normal(size=3) * 0.01)), _spd(rng), "b")
        fused = covariance_intersection(a, b)
        # the weight that minimises det: never worse than taking the surer estimate alone
        det = np.linalg.det(fused.covariance)
        assert det <= min(np.linalg.det(a.covariance), np.linalg.det(b.covariance)) * (1 + 1e-9)
        assert np.all(np.linalg.eigvalsh(fused.covariance) > 0)
        # one estimate received twice (fully correlated) is not twice as sure, as naive fusion would make it
        twice = covariance_intersection(a, Route(a.transform, a.covariance, "again"))
        np.testing.assert_allclose(twice.covariance, a.covariance, rtol=1e-9)
    loose = Route(gtsam.Pose2(1.0, 0.0, 0.0), np.eye(3), "loose")
    sure = Route(gtsam.Pose2(0.0, 0.0, 0.0), np.eye(3) * 1e-4, "sure")
    fused = covariance_intersection(loose, sure)
    assert abs(fused.transform.x()) < 1e-3 and np.allclose(fused.covariance, sure.covariance)


def test_agree_is_a_chi_square_test_on_the_difference():
    sure = np.diag([0.01, 0.01, 1e-4])
    a = Route(gtsam.Pose2(0.0, 0.0, 0.0), sure, "a")
    assert agree(a, Route(gtsam.Pose2(0.2, 0.0, 0.0), sure, "b"), GATE)  # d^2 = 0.04 / 0.02 = 2
    assert not agree(a, Route(gtsam.Pose2(0.7, 0.0, 0.0), sure, "b"), GATE)  # d^2 = 24.5


def _route(x, via, sigma=0.05):
    return Route(gtsam.Pose2(x, 0.0, 0.0), np.diag([sigma**2, sigma**2, 1e-4]), via)


def test_a_wrong_estimate_against_two_agreeing_routes_restarts_at_their_consensus():
    decision = team_estimate(_route(3.0, "direct"), True, [_route(0.0, "reverse"), _route(0.02, "r3")], GATE, 2)
    assert decision.restart and decision.support == 2
    assert abs(decision.route.transform.x() - 0.01) < 0.02
    # with one route against it, the direct estimate stands
    decision = team_estimate(_route(3.0, "direct"), True, [_route(0.0, "reverse")], GATE, 2)
    assert decision.route is None and not decision.restart


def test_an_agreeing_estimate_is_fused_and_an_outlying_route_is_left_out():
    routes = [_route(0.01, "reverse", 0.03), _route(0.0, "r3", 0.04), _route(5.0, "r4", 0.03)]
    decision = team_estimate(_route(0.05, "direct", 0.5), True, routes, GATE, 2)
    assert not decision.restart and decision.support == 2 and decision.route.via.startswith("direct")
    assert abs(decision.route.transform.x()) < 0.05
    assert np.linalg.det(decision.route.covariance) < np.linalg.det(_route(0, "", 0.5).covariance)


def test_an_untrusted_estimate_takes_the_consensus_and_restarts_only_where_they_disagree():
    far = team_estimate(_route(4.0, "direct", 10.0), False, [_route(0.0, "reverse")], GATE, 2)
    assert far.route.via == "reverse" and not far.restart  # within its loose covariance: they agree
    far = team_estimate(_route(4.0, "direct", 0.1), False, [_route(0.0, "reverse")], GATE, 2)
    assert far.route.via == "reverse" and far.restart


def _estimate(x, sigma=0.05, coupled=True):
    cov = np.diag([sigma**2, sigma**2, 1e-4])
    return AlignmentEstimate(
        0.0, gtsam.Pose2(x, 0.0, 0.0), cov, cov, coupled=coupled, smoothed=True, covariance_rate=np.eye(3) * 1e-4
    )


def _share(sender, stamp, entries):
    return MapShare(sender, stamp, (), Pose(0.0, 0.0, 0.0), np.zeros((3, 3)), entries)


def test_team_alignment_routes_through_a_third_robot_and_ages_shares():
    team = TeamAlignment("r0", TeamConfig(max_age=2.0))
    cov = np.diag([0.01, 0.01, 1e-4])
    # r2's estimate of T_2^1 (x + 1) and r1's of T_1^0 (x - 3); r0 holds T_0^2 (x + 2) and a wrong T_0^1
    team.observe(_share("r2", 10.0, (AlignmentEntry("r1", 10.0, Pose(1.0, 0.0, 0.0), cov, np.eye(3) * 1e-3),)))
    team.observe(_share("r1", 10.0, (AlignmentEntry("r0", 10.0, Pose(-3.0, 0.0, 0.0), cov, np.eye(3) * 1e-3),)))
    own = {"r1": _estimate(8.0), "r2": _estimate(2.0)}
    routes = {r.via: r for r in team.routes("r1", 10.5, own)}
    assert set(routes) == {"reverse", "r2"}
    assert routes["reverse"].transform.x() == pytest.approx(3.0) and routes["r2"].transform.x() == pytest.approx(3.0)
    np.testing.assert_allclose(routes["reverse"].covariance[2, 2], 1e-4 + 1e-3 * 0.5)  # grown by the rate
    refined, restarts = team.refine(10.5, own)
    assert refined["r1"].transform.x() == pytest.approx(3.0, abs=0.01) and "r1" in restarts
    assert team.routes("r1", 12.5, own) == []  # older than max_age
    team.forget("r1")
    assert [r.via for r in team.routes("r1", 10.5, own)] == ["r2"]


def test_untrusted_shares_and_disabled_team_change_nothing():
    cov = np.diag([0.01, 0.01, 1e-4])
    team = TeamAlignment("r0", TeamConfig())
    team.observe(_share("r1", 1.0, (AlignmentEntry("r0", 1.0, Pose(5.0, 0.0, 0.0), cov, cov, trusted=False),)))
    own = {"r1": _estimate(0.0)}
    assert team.refine(1.0, own)[0]["r1"] is own["r1"]
    off = TeamAlignment("r0", TeamConfig(enabled=False))
    off.observe(_share("r1", 1.0, (AlignmentEntry("r0", 1.0, Pose(5.0, 0.0, 0.0), cov, cov),)))
    assert off.refine(1.0, own) == (own, {})


def _entries():
    cov = np.array([[0.02, 0.001, 0.0], [0.001, 0.03, 0.0002], [0.0, 0.0002, 0.001]])
    return (
        AlignmentEntry("r1", 9.5, Pose(1.25, -3.5, 0.3), cov, cov * 0.01, trusted=True),
        AlignmentEntry("r2", 9.0, Pose(-0.5, 2.0, -2.9), cov * 2, cov * 0.0, trusted=False),
    )


def test_alignment_entries_round_trip_exactly_and_old_versions_carry_none():
    share = _share("r0", 10.0, _entries())
    decoded = decode_message(encode_message(share))
    assert len(decoded.alignments) == 2
    for a, b in zip(share.alignments, decoded.alignments, strict=True):
        assert (a.neighbor, a.stamp, a.transform, a.trusted) == (b.neighbor, b.stamp, b.transform, b.trusted)
        assert a.covariance.tobytes() == b.covariance.tobytes() and a.rate.tobytes() == b.rate.tobytes()
    payload = bytearray(encode_message(share))
    payload[2] = 2  # a version 2 decoder does not know flag 8
    with pytest.raises(WireFormatError, match="unknown flag bits 0x08"):
        decode_message(bytes(payload))
    plain = _share("r0", 10.0, ())
    payload = bytearray(encode_message(plain))
    payload[2] = 2
    assert decode_message(bytes(payload)).alignments == ()


@pytest.mark.parametrize(
    "entry, words",
    [
        (AlignmentEntry("r0", 9.0, Pose(0.0, 0.0, 0.0), np.eye(3), np.zeros((3, 3))), "sender itself"),
        (AlignmentEntry("r1", 11.0, Pose(0.0, 0.0, 0.0), np.eye(3), np.zeros((3, 3))), "after the map"),
        (AlignmentEntry("r1", 9.0, Pose(1e9, 0.0, 0.0), np.eye(3), np.zeros((3, 3))), "transform position"),
        (AlignmentEntry("r1", 9.0, Pose(0.0, 0.0, 0.0), -np.eye(3), np.zeros((3, 3))), "not positive definite"),
        (AlignmentEntry("r1", 9.0, Pose(0.0, 0.0, 0.0), np.eye(3), -np.eye(3)), "rates"),
        (
            AlignmentEntry("r1", 9.0, Pose(0.0, 0.0, 0.0), np.triu(np.ones((3, 3))) + np.eye(3), np.zeros((3, 3))),
            "symmetric",
        ),
    ],
)
def test_bad_alignment_entries_are_named(entry, words):
    problem = message_problem(_share("r0", 10.0, (entry,)))
    assert problem is not None and words in problem


def test_two_entries_for_one_neighbour_are_refused():
    entry = _entries()[0]
    assert "two entries" in message_problem(_share("r0", 10.0, (entry, entry)))


def test_a_fused_estimate_is_propagated_between_changes_and_recomputed_after_one():
    cov = np.diag([0.01, 0.01, 1e-4])
    team = TeamAlignment("r0", TeamConfig())
    team.observe(_share("r1", 10.0, (AlignmentEntry("r0", 10.0, Pose(0.02, 0.0, 0.0), cov, cov * 0.0),)))
    own = {"r1": _estimate(0.0, sigma=0.2)}
    first = team.refine(10.0, own)[0]["r1"]
    later = team.refine(10.5, own)[0]["r1"]  # nothing changed: the same estimate, grown at the pair's rate
    assert later.transform.equals(first.transform, 0.0)
    np.testing.assert_allclose(later.tracker_covariance, first.tracker_covariance + np.eye(3) * 1e-4 * 0.5)
    team.observe(_share("r1", 10.5, (AlignmentEntry("r0", 10.5, Pose(0.04, 0.0, 0.0), cov, cov * 0.0),)))
    moved = team.refine(10.5, own)[0]["r1"]
    assert moved.transform.x() < first.transform.x() - 0.01  # the reverse of the newer share
