"""The parts of the graph aligner on their own: the smoother's drift rate, the landmark pairs of the map
shares, and the trust state's validation from the maps."""

from __future__ import annotations

import gtsam
import numpy as np

from motlee_graph.alignment.correspondences import LandmarkPairs
from motlee_graph.alignment.graph import GraphStatistics
from motlee_graph.alignment.smoother import AlignmentSmoother
from motlee_graph.alignment.trust import AlignmentTrust
from motlee_graph.config import CorrespondenceConfig, SmootherConfig, TrustConfig
from motlee_graph.geometry import adjoint
from motlee_graph.transport.messages import LandmarkEntry

TRUTH = gtsam.Pose2(2.0, -1.0, 0.5)
CONES = np.array([[0.0, 0.0], [4.0, 1.0], [1.0, 5.0], [-3.0, 2.0]])


def _smoother(initial=TRUTH):
    return AlignmentSmoother(SmootherConfig(), initial, GraphStatistics(), "i->j")


def _map(points, stamp, observed=True):
    """Landmark entries (ids c0, c1, ...) at ``points``, each observed at ``stamp`` when ``observed``."""
    cov = np.eye(2) * 0.01
    return tuple(
        LandmarkEntry(
            f"c{n}",
            p,
            cov,
            stamp,
            1,
            p if observed else None,
            cov if observed else None,
            int(observed),
            stamp if observed else None,
        )
        for n, p in enumerate(points)
    )


def test_the_drift_rate_follows_the_neighbours_odometry_at_an_unchanged_estimate():
    """The rate Q = floor + Q_i + Ad(X^-1) Q_j Ad(X^-1)^T is recomputed when j's drift rate changes, although
    the estimate X has not moved."""
    smoother = _smoother()
    before = smoother.drift_rate().copy()
    q_j = np.diag([4e-4, 1e-4, 2e-5])
    smoother.observe_neighbor(10.0, gtsam.Pose2(), np.zeros((3, 3)))
    smoother.observe_neighbor(12.0, gtsam.Pose2(), 2.0 * q_j)  # grew by q_j per second
    ad = adjoint(TRUTH.inverse())
    np.testing.assert_allclose(smoother.drift_rate(), before + ad @ q_j @ ad.T, rtol=1e-9, atol=1e-15)


def test_landmark_pairs_use_each_new_observation_once():
    smoother = _smoother()
    smoother.start(0.0, gtsam.Pose2(), np.eye(3) * 1e-6)
    landmarks = LandmarkPairs(CorrespondenceConfig(), smoother)
    theirs = np.array([TRUTH.transformFrom(p) for p in CONES])
    assert landmarks.update(1.0, _map(CONES[:1], 1.0), _map(theirs, 1.0)) is None  # one landmark: no map
    assert landmarks.maps is None
    pairs = landmarks.update(2.0, _map(CONES, 2.0), _map(theirs, 2.0))
    assert len(pairs) == len(CONES)
    np.testing.assert_array_equal(np.concatenate([p.own for p in pairs]), CONES)
    np.testing.assert_allclose(np.concatenate([p.neighbor for p in pairs]), theirs)
    assert all(p.stamps[0] == 2.0 for p in pairs)
    assert landmarks.agreement(TRUTH) == len(CONES)
    # the next share brings no new detection: the same maps, but nothing to pair
    assert landmarks.update(3.0, _map(CONES, 2.0, observed=False), _map(theirs, 2.0, observed=False)) == []


def test_the_maps_validate_an_estimate_they_agree_with_and_not_another():
    theirs = np.array([TRUTH.transformFrom(p) for p in CONES])
    for initial, expected in ((TRUTH, True), (TRUTH.compose(gtsam.Pose2(2.0, 0.0, 0.2)), False)):
        smoother = _smoother(initial)
        smoother.start(0.0, gtsam.Pose2(), np.eye(3) * 1e-6)
        landmarks = LandmarkPairs(CorrespondenceConfig(), smoother)
        trust = AlignmentTrust(TrustConfig(), smoother, landmarks, smoother.stats, prior_known=True)
        landmarks.update(1.0, _map(CONES, 1.0), _map(theirs, 1.0))
        trust.validate_with_maps()
        assert trust.validated is expected
        assert trust.candidate is None


def _validated_trust(config: TrustConfig | None = None):
    smoother = _smoother()
    smoother.start(0.0, gtsam.Pose2(), np.eye(3) * 1e-6)
    landmarks = LandmarkPairs(CorrespondenceConfig(), smoother)
    trust = AlignmentTrust(config or TrustConfig(), smoother, landmarks, GraphStatistics(), prior_known=True)
    landmarks.update(1.0, _map(CONES, 1.0), _map(np.array([TRUTH.transformFrom(p) for p in CONES]), 1.0))
    trust.validate_with_maps()
    assert trust.validated
    return smoother, trust


def test_validation_lapses_as_the_uncertainty_grows_and_stops_registration_until_regained():
    """Without correspondences for a while the estimate can no longer tell nearby objects apart: pairs made by
    association under it (the tracker's, registered ones) would be guesses."""
    smoother, trust = _validated_trust()
    # the detections the robots share lie 6 m out: a heading sigma of 0.1 rad there is 0.6 m
    trust.window.append(1.0, np.array([[6.0, 0.0]]), np.array([TRUTH.transformFrom(np.array([6.0, 0.0]))]))
    smoother.covariance = np.diag([0.01, 0.01, 0.002])  # 0.1 m, 0.045 rad: 0.29 m at 6 m
    assert trust.is_validated() and trust.may_register()
    smoother.covariance = np.diag([0.01, 0.01, 0.01])  # 0.1 rad: 0.6 m at 6 m
    assert not trust.is_validated() and not trust.may_register()
    assert trust.validated is False
    trust.validate_with_maps()  # association-free evidence regains it
    assert trust.validated and trust.may_register()
    never = _validated_trust(TrustConfig(validation_lapse_sigma=None))[1]
    never._smoother.covariance = np.eye(3)
    assert never.is_validated()


def test_an_estimate_made_elsewhere_is_permitted_only_where_the_pairs_own_evidence_favours_it():
    smoother, trust = _validated_trust()
    wrong = TRUTH.compose(gtsam.Pose2(1.5, 0.0, 0.3))
    assert not trust.permits(wrong)  # the maps agree with ours, not with it
    assert not trust.permits(TRUTH)  # no better than ours: no move
    smoother.transform = wrong  # ours went wrong: the maps favour the truth
    assert trust.permits(TRUTH)
    # nothing seen together: nothing supports a move
    smoother = _smoother(wrong)
    smoother.start(0.0, gtsam.Pose2(), np.eye(3) * 1e-6)
    alone = AlignmentTrust(
        TrustConfig(), smoother, LandmarkPairs(CorrespondenceConfig(), smoother), GraphStatistics(), prior_known=True
    )
    assert not alone.permits(TRUTH)


def test_a_validated_estimate_yields_to_a_far_alternative_only_with_the_support_that_placed_it():
    """``relocalization_established_ratio``: a validated estimate that once explained 50 window pairs is not
    replaced by a far alternative (turned by 180 degrees: the window's detections move metres) that explains
    30, but is by one that explains 50; a drift correction (1.4 m: within four inlier distances) is not held
    back by that condition, though its jump lies beyond the estimate's covariance (0.3 m prior, chi-square
    99.9 % bound). A runner-up 0.3 m from the winner is the same alignment drifted (no rival); one turned by
    180 degrees is another."""
    from motlee_graph.alignment.relocalization import Hypothesis

    smoother = _smoother()
    smoother.start(0.0, gtsam.Pose2(), np.eye(3) * 1e-6)
    landmarks = LandmarkPairs(CorrespondenceConfig(), smoother)
    trust = AlignmentTrust(TrustConfig(), smoother, landmarks, smoother.stats, prior_known=True)
    for n, stamp in enumerate(np.arange(0.0, 2.0, 0.1)):  # two people walking in front of robot i
        own = np.array([[2.0 + 0.1 * n, 1.0], [3.0, -1.0 + 0.1 * n]])
        trust.observe(stamp, own, np.array([TRUTH.transformFrom(p) for p in own]))
    trust._validated, trust._established = True, 50
    swap = TRUTH.compose(gtsam.Pose2(5.0, 0.0, np.pi))
    drifted = TRUTH.compose(gtsam.Pose2(1.4, 0.0, 0.0))
    assert trust._beyond_covariance(drifted, 2.0) and trust._beyond_covariance(swap, 2.0)
    assert not trust._displaces_established(Hypothesis(swap, 30, 0.2, 10))
    assert trust._displaces_established(Hypothesis(swap, 50, 0.2, 10))
    assert trust._displaces_established(Hypothesis(drifted, 30, 0.2, 10))
    winner = Hypothesis(TRUTH, 40, 0.2, 10)
    assert not trust._distinct(winner, Hypothesis(TRUTH.compose(gtsam.Pose2(0.3, 0.0, 0.0)), 20, 0.2, 5))
    assert trust._distinct(winner, Hypothesis(swap, 20, 0.2, 5))
    trust.config = TrustConfig(relocalization_established_ratio=0.0)
    assert trust._displaces_established(Hypothesis(swap, 30, 0.2, 10))


def _crowd_window(trust, rng, shared: bool):
    """8 s at 10 Hz of 16 people walking in a 10 m square in front of robot i; robot j sees them too
    (``shared``) or 16 other people in the same place."""
    start, velocity = rng.uniform(0, 10, (2, 16, 2)), rng.normal(0, 1.0, (2, 16, 2))
    for k in range(80):
        people = start + velocity * 0.1 * k
        own = people[0] + rng.normal(0, 0.05, (16, 2))
        seen_by_j = people[0] if shared else people[1]
        theirs = np.array([TRUTH.transformFrom(p) for p in seen_by_j]) + rng.normal(0, 0.05, (16, 2))
        trust.observe(0.1 * k, own, theirs)


def test_a_winner_must_beat_the_best_chance_fit_of_the_same_crowd():
    """``relocalization_chance_test``: where robot j sees the same 16 people, the search's winner explains
    many times the pairs of the best fit on the window decorrelated in time and passes; where j sees 16 other
    people, the winner is itself a chance fit (with several stamps of two pairs at once, so
    ``relocalization_min_simultaneous`` alone would let it through) and fails."""
    from motlee_graph.alignment.relocalization import ransac_concurrent

    outcomes = {}
    for shared in (True, False):
        rng = np.random.default_rng(4)
        smoother = _smoother(gtsam.Pose2())
        smoother.start(0.0, gtsam.Pose2(), np.eye(3) * 1e-6)
        landmarks = LandmarkPairs(CorrespondenceConfig(), smoother)
        trust = AlignmentTrust(TrustConfig(), smoother, landmarks, smoother.stats, prior_known=True)
        _crowd_window(trust, rng, shared)
        best = ransac_concurrent(trust.window.pairs(), 0.4, 200, np.random.default_rng(0))
        outcomes[shared] = (best, trust._beats_chance(best))
    true_fit, passed = outcomes[True]
    assert np.abs(gtsam.Pose2.Logmap(true_fit.transform.between(TRUTH))).max() < 0.05 and passed
    chance_fit, passed = outcomes[False]
    assert chance_fit.simultaneous >= TrustConfig().relocalization_min_simultaneous and not passed
