"""The GTSAM alignment back end: factors, random-walk model, outlier robustness and covariance consistency."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.alignment.correspondences import DetectionFrame, untaken_detections
from motlee_graph.alignment.graph import GraphAligner
from motlee_graph.config import CorrespondenceConfig, GraphConfig, SmootherConfig, TrustConfig
from motlee_graph.config.loader import replace_path
from motlee_graph.geometry import adjoint, nearest_spd
from motlee_graph.io.messages import Odometry, Pose
from motlee_graph.transport.messages import MapShare
from motlee_graph.types import AlignerInput, DynamicCorrespondence, Sightings

CHI2_3_95 = 7.815


def _numerical_jacobian(fn, pose: gtsam.Pose2, eps: float = 1e-6) -> np.ndarray:
    columns = []
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = eps
        plus = fn(pose.retract(step))
        minus = fn(pose.retract(-step))
        columns.append((plus - minus) / (2 * eps))
    return np.stack(columns, axis=1)


@pytest.mark.parametrize("seed", range(4))
def test_known_landmark_factor_error_and_jacobian(seed):
    """error = X p_i - p_j; the whitened Jacobian matches central differences on right perturbations."""
    rng = np.random.default_rng(seed)
    pose = gtsam.Pose2(*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi))
    p_i, p_j = rng.uniform(-5, 5, (2, 2))
    cov = np.array([[0.04, 0.01], [0.01, 0.09]])
    noise = gtsam.noiseModel.Gaussian.Covariance(cov)
    factor = gtsam.KnownLandmarkFactor2Pose2(1, p_i, p_j, noise)
    values = gtsam.Values()
    values.insert(1, pose)
    np.testing.assert_allclose(factor.unwhitenedError(values), pose.transformFrom(p_i) - p_j, atol=1e-12)

    def whitened(x: gtsam.Pose2) -> np.ndarray:
        v = gtsam.Values()
        v.insert(1, x)
        return noise.whiten(factor.unwhitenedError(v))

    jacobian, _ = factor.linearize(values).jacobian()
    np.testing.assert_allclose(jacobian, _numerical_jacobian(whitened, pose), atol=1e-6)


def test_between_factor_jacobians():
    pose_a, pose_b = gtsam.Pose2(1.0, 2.0, 0.3), gtsam.Pose2(1.2, 1.9, 0.35)
    noise = gtsam.noiseModel.Gaussian.Covariance(np.diag([0.01, 0.02, 0.003]))
    factor = gtsam.BetweenFactorPose2(1, 2, gtsam.Pose2(), noise)
    values = gtsam.Values()
    values.insert(1, pose_a)
    values.insert(2, pose_b)
    jacobian, _ = factor.linearize(values).jacobian()

    def whitened_a(x):
        return noise.whiten(gtsam.Pose2.Logmap(x.between(pose_b)))

    def whitened_b(x):
        return noise.whiten(gtsam.Pose2.Logmap(pose_a.between(x)))

    np.testing.assert_allclose(jacobian[:, :3], _numerical_jacobian(whitened_a, pose_a), atol=1e-6)
    np.testing.assert_allclose(jacobian[:, 3:], _numerical_jacobian(whitened_b, pose_b), atol=1e-6)


def test_alignment_random_walk_covariance_matches_both_local_frames_drift():
    """T_i^j = inv(W_T_Lj) W_T_Li; right perturbations of W_T_Li and W_T_Lj with covariances Q_i, Q_j move
    T_i^j by a right perturbation of covariance Q_i + Ad(T^-1) Q_j Ad(T^-1)^T (Monte Carlo)."""
    rng = np.random.default_rng(5)
    w_i, w_j = gtsam.Pose2(1.0, -2.0, 0.4), gtsam.Pose2(-3.0, 1.0, -1.1)
    q_i = np.diag([4e-4, 1e-4, 2e-5])
    q_j = np.array([[3e-4, 1e-4, 0.0], [1e-4, 2e-4, 1e-5], [0.0, 1e-5, 4e-5]])
    t = w_j.between(w_i)
    samples = []
    for _ in range(20000):
        wi = w_i.compose(gtsam.Pose2.Expmap(rng.multivariate_normal(np.zeros(3), q_i)))
        wj = w_j.compose(gtsam.Pose2.Expmap(rng.multivariate_normal(np.zeros(3), q_j)))
        samples.append(gtsam.Pose2.Logmap(t.between(wj.between(wi))))
    ad = adjoint(t.inverse())
    predicted = q_i + ad @ q_j @ ad.T
    np.testing.assert_allclose(np.cov(np.array(samples).T), predicted, rtol=0.05, atol=2e-6)

    # ... and the aligner uses exactly that rate, from both robots' odometry covariance growth
    cfg = GraphConfig(smoother=SmootherConfig(random_walk_floor_translation=1e-9, random_walk_floor_heading_deg=1e-9))
    aligner = GraphAligner("a", "b", t, cfg)
    identity, zero = Pose(0, 0, 0), np.zeros((3, 3))
    shares = {0: MapShare("b", 100.0, (), identity, zero), 10: MapShare("b", 101.0, (), identity, q_j)}
    for k in range(12):  # own odometry: stationary, covariance growing by q_i per second
        stamp = 100.0 + 0.1 * k
        share = shares.get(k)
        aligner.update(
            AlignerInput(
                stamp, Odometry("a", stamp, identity, q_i * 0.1 * k), own_map=() if share else None, neighbor_map=share
            )
        )
    assert aligner.transform.equals(t, 1e-9)  # no correspondences: the estimate stayed at the prior
    ad = adjoint(aligner.transform.inverse())
    np.testing.assert_allclose(aligner.smoother.drift_rate(), q_i + ad @ q_j @ ad.T, rtol=1e-6, atol=1e-15)


class _Run:
    """A synthetic pair: T_i^j(t) drifts as a right-perturbation random walk consistent with robot i's
    growing odometry covariance; each frame brings concurrent detections p_j = T(t) p_i + noise."""

    def __init__(self, seed: int, *, outliers: float = 0.0, seconds: float = 60.0, points: int = 3, misplaced: int = 0):
        self.misplaced = misplaced
        """Persistent wrong pairs per frame: a cone of i's paired with a point 0.5 m from its counterpart (a
        cone next to it in j's map), as a mismatch between the maps repeats share after share."""
        self.rng = np.random.default_rng(seed)
        self.q = np.diag([0.02**2, 0.02**2, np.radians(0.3) ** 2])  # per second
        self.sigma = 0.08
        self.outliers = outliers
        self.frames = int(seconds * 10)
        self.points = points
        self.truth0 = gtsam.Pose2(2.0, -1.0, 0.5)

    def replay(self, config: GraphConfig, gate: float | None = None, before_frame=None):
        """Errors and NEES after each period's update, and the aligner; ``before_frame(aligner)`` runs before
        each frame's update."""
        aligner = GraphAligner("i", "j", self.truth0, config)
        if gate is not None:
            aligner.smoother.gate = gate  # switch the consistency test off
        truth = self.truth0
        cov = np.eye(2) * self.sigma**2
        errors, nees = [], []
        last_states = 0
        for k in range(self.frames):
            stamp = 1000.0 + 0.1 * k
            if k:
                truth = truth.compose(gtsam.Pose2.Expmap(self.rng.multivariate_normal(np.zeros(3), self.q * 0.1)))
            correspondences = []
            for n in range(self.points):
                p_i = self.rng.uniform(-5, 5, 2)
                p_j = truth.transformFrom(p_i) + self.rng.normal(0, self.sigma / np.sqrt(2), 2)
                if self.rng.random() < self.outliers:
                    p_j = self.rng.uniform(-6, 6, 2) + truth.transformFrom(np.zeros(2))
                correspondences.append(DynamicCorrespondence("j", stamp, f"t{n}", p_i, cov / 2, p_j, cov / 2, p_i))
            for n in range(self.misplaced):
                cone = np.array([4.0, 3.0])
                p_j = truth.transformFrom(cone) + np.array([0.5, 0.0]) + self.rng.normal(0, self.sigma / np.sqrt(2), 2)
                correspondences.append(DynamicCorrespondence("j", stamp, f"w{n}", cone, cov / 2, p_j, cov / 2, cone))
            odometry = Odometry("i", stamp, Pose(0, 0, 0), self.q * 0.1 * k)
            if before_frame is not None:
                before_frame(aligner)
            aligner.update(AlignerInput(stamp, odometry, tuple(correspondences)))
            if aligner.stats.states > last_states:  # a period's update just ran: X_k is at this stamp
                last_states = aligner.stats.states
                estimate = aligner.estimate(stamp)
                xi = gtsam.Pose2.Logmap(estimate.transform.between(truth))
                errors.append(xi)
                nees.append(float(xi @ np.linalg.solve(estimate.covariance, xi)))
        return np.array(errors[5:]), np.array(nees[5:]), aligner


CONFIG = GraphConfig(
    smoother=SmootherConfig(
        random_walk_floor_translation=1e-6,
        random_walk_floor_heading_deg=1e-6,
        prior_sigma_translation=0.1,
        prior_sigma_heading_deg=1.0,
    ),
    correspondences=CorrespondenceConfig(use_static=False),
    trust=TrustConfig(relocalization=False),
)


def test_smoother_follows_a_drifting_transform_through_20_percent_outliers():
    errors, _, aligner = _Run(0, outliers=0.2).replay(CONFIG)
    translation = np.linalg.norm(errors[:, :2], axis=1)
    heading = np.degrees(np.abs(errors[:, 2]))
    assert np.median(translation) < 0.03
    assert np.percentile(translation, 95) < 0.08
    assert np.median(heading) < 0.3
    assert aligner.stats.rejected > 0.1 * 0.2 * 3 * 600  # most outliers were rejected by the consistency test
    # the truth drifted far more than the error: the smoother did follow it
    drift = np.linalg.norm(gtsam.Pose2.Logmap(_Run(0).truth0.between(aligner.transform))[:2])
    assert drift > 5 * np.median(translation)


def test_without_robust_loss_and_gate_outliers_hurt():
    """The same data with a plain Gaussian loss and no consistency test: the error grows (the test above
    is not passing by luck)."""
    plain = replace_path(CONFIG, "smoother.robust_loss", "none")
    robust, _, _ = _Run(0, outliers=0.2).replay(CONFIG)
    naive, _, _ = _Run(0, outliers=0.2).replay(plain, gate=np.inf)
    assert np.median(np.linalg.norm(naive[:, :2], axis=1)) > 2 * np.median(np.linalg.norm(robust[:, :2], axis=1))


def test_a_persistent_wrong_pairing_pulls_a_huber_estimate_and_not_a_cauchy_one():
    """Two of every frame's four pairs are one cone paired 0.5 m off its counterpart, inside the consistency
    gate. The Huber loss, whose influence never falls, is captured by them (about 0.23 m off) in 3 of these 8
    seeded runs; the redescending Cauchy loss (the default) in none."""
    medians = {}
    for loss in ("huber", "cauchy"):
        config = replace_path(CONFIG, "smoother.robust_loss", loss)
        medians[loss] = [
            np.median(np.linalg.norm(_Run(seed, seconds=40.0, points=2, misplaced=2).replay(config)[0][:, :2], axis=1))
            for seed in range(8)
        ]
    assert sum(m > 0.15 for m in medians["huber"]) >= 2
    assert max(medians["cauchy"]) < 0.05


def test_marginal_covariance_is_consistent_monte_carlo():
    """Mean NEES near 3 and at least 90 % of samples under the 95 % chi-square bound, over seeded runs."""
    all_nees = []
    for seed in range(6):
        _, nees, _ = _Run(100 + seed, seconds=40.0, points=2).replay(CONFIG)
        all_nees.append(nees)
    nees = np.concatenate(all_nees)
    assert 2.4 < nees.mean() < 3.6
    assert np.mean(nees < CHI2_3_95) >= 0.90


def test_periods_without_correspondences_still_propagate_with_growing_uncertainty():
    aligner = GraphAligner("i", "j", gtsam.Pose2(1.0, 0.0, 0.1), CONFIG)
    q = np.diag([1e-4, 1e-4, 1e-5])
    sigmas = []
    for k in range(100):
        stamp = 50.0 + 0.1 * k
        aligner.update(AlignerInput(stamp, Odometry("i", stamp, Pose(0, 0, 0), q * 0.1 * k)))
        sigmas.append(np.sqrt(aligner.estimate(stamp).covariance[0, 0]))
    assert aligner.stats.states >= 10
    assert np.all(np.diff(sigmas) >= -1e-12)
    assert sigmas[-1] > sigmas[0]
    # the estimate does not move without information
    assert np.allclose(gtsam.Pose2.Logmap(aligner.transform), gtsam.Pose2.Logmap(gtsam.Pose2(1.0, 0.0, 0.1)))
    # the fed-back covariance is symmetric positive definite
    cov = aligner.estimate(60.0).covariance
    assert np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() > 0
    np.testing.assert_allclose(nearest_spd(cov), cov, atol=1e-15)


def test_graph_nocov_reports_but_does_not_feed_the_covariance():
    cfg = GraphConfig(feed_covariance=False)
    aligner = GraphAligner("i", "j", gtsam.Pose2(), cfg)
    aligner.update(AlignerInput(1.0, Odometry("i", 1.0, Pose(0, 0, 0), np.zeros((3, 3)))))
    estimate = aligner.estimate(1.0)
    assert estimate.tracker_covariance is None
    assert estimate.covariance is not None and np.linalg.eigvalsh(estimate.covariance).min() > 0


class _FailingOnce:
    """Wraps a gtsam smoother: its next update raises like gtsam's IndeterminateLinearSystem."""

    def __init__(self, smoother):
        self._smoother = smoother
        self.armed = True

    def update(self, *args):
        if self.armed:
            self.armed = False
            raise RuntimeError("Indeterminate linear system detected while working near variable x7")
        return self._smoother.update(*args)

    def __getattr__(self, name):
        return getattr(self._smoother, name)


def test_a_failed_smoother_update_restarts_from_the_last_estimate_and_goes_on(caplog):
    """An ill-conditioned window must not end the replay: the aligner restarts at the new state with the
    last estimate and its propagated covariance as the prior, says so, and keeps tracking the truth."""
    seen = {}

    def fail_the_update_after_15_states(aligner):
        if aligner.stats.states == 15 and "before" not in seen:
            seen["before"] = (aligner.transform, aligner.covariance.copy())
            aligner.smoother.isam = _FailingOnce(aligner.smoother.isam)
        elif aligner.stats.restarts == 1 and "after" not in seen:  # the frame after the failed update
            seen["after"] = (aligner.transform, aligner.covariance.copy())

    with caplog.at_level("WARNING"):
        errors, _, aligner = _Run(3, seconds=30.0).replay(CONFIG, before_frame=fail_the_update_after_15_states)
    (before, before_cov), (after, after_cov) = seen["before"], seen["after"]
    np.testing.assert_allclose(gtsam.Pose2.Logmap(after), gtsam.Pose2.Logmap(before))
    assert np.linalg.eigvalsh(after_cov - before_cov).min() >= -1e-15  # inflated, not shrunk
    assert aligner.stats.restarts == 1
    assert "smoother update failed" in caplog.text and "i->j" in caplog.text
    assert aligner.stats.states >= 29  # it went on after the restart
    assert np.median(np.linalg.norm(errors[-10:, :2], axis=1)) < 0.05


def _feed_concurrent(aligner, rng, seconds, start, transform_of_frame, points=3):
    """Stationary robot i; each 10 Hz frame, ``points`` detections and j's view of them through
    ``transform_of_frame(stamp)`` (None: j sees unrelated points), 2 cm noise."""
    for k in range(int(seconds * 10)):
        stamp = start + 0.1 * k
        own = rng.uniform(-5, 5, (points, 2))
        transform = transform_of_frame(stamp)
        if transform is None:
            theirs = rng.uniform(-15, 15, (points, 2))
        else:
            theirs = np.array([transform.transformFrom(p) for p in own]) + rng.normal(0, 0.02, (points, 2))
        odometry = Odometry("i", stamp, Pose(0, 0, 0), np.eye(3) * 1e-6)
        aligner.update(AlignerInput(stamp, odometry, own=Sightings(own), neighbor=Sightings(theirs)))


RELOCALIZING = GraphConfig(
    smoother=SmootherConfig(prior_sigma_translation=0.3, prior_sigma_heading_deg=3.0),
    correspondences=CorrespondenceConfig(use_static=False),
)
TRUTH = gtsam.Pose2(2.0, -1.0, 0.5)
THREE_METRES_OFF = TRUTH.compose(gtsam.Pose2(3.0, 0.0, 0.3))  # a wrong initial alignment


def _assert_relocalised_to(aligner, truth):
    xi = gtsam.Pose2.Logmap(aligner.transform.between(truth))
    assert np.linalg.norm(xi[:2]) < 0.05 and abs(xi[2]) < np.radians(1.0)


# searching only at the checks, one period apart, so that each test below sees one decision per check
AT_CHECKS = replace_path(RELOCALIZING, "trust.relocalization_startup_search", False)


def test_relocalisation_waits_for_later_detections_to_confirm_the_candidate():
    """A prior 3 m off: the check at 1 s finds the true alignment but only proposes it (the estimate is
    contested, so the tracker gets nothing of j's); detections after that support it, so at 2 s the
    smoother restarts there, validated."""
    truth, wrong = TRUTH, THREE_METRES_OFF
    aligner = GraphAligner("i", "j", wrong, AT_CHECKS)
    rng = np.random.default_rng(0)
    _feed_concurrent(aligner, rng, 1.1, 1000.0, lambda _: truth)
    assert aligner.stats.relocalizations == 0
    assert aligner.trust.candidate is not None
    assert not aligner.estimate(1001.0).coupled
    _feed_concurrent(aligner, rng, 1.0, 1001.1, lambda _: truth)
    assert aligner.stats.relocalizations == 1
    _assert_relocalised_to(aligner, truth)
    assert aligner.estimate(1002.1).coupled


def test_a_candidate_that_later_detections_do_not_support_is_never_adopted():
    """A burst of detections that fits another alignment, then detections that fit none: the candidate
    is proposed again from the burst while it is in the window, and refused every time."""
    prior = gtsam.Pose2(2.0, -1.0, 0.5)
    other = prior.compose(gtsam.Pose2(4.0, 1.0, -0.4))
    aligner = GraphAligner("i", "j", prior, AT_CHECKS)
    rng = np.random.default_rng(1)
    _feed_concurrent(aligner, rng, 1.1, 1000.0, lambda _: other)
    assert aligner.trust.candidate is not None
    _feed_concurrent(aligner, rng, 6.0, 1001.1, lambda _: None)
    assert aligner.stats.relocalizations == 0
    assert aligner.transform.equals(prior, 1e-9)


def test_the_startup_search_finds_a_wrong_prior_before_the_first_check():
    """The same 3 m error, searched on every frame until the first check: the candidate is there once the
    window holds enough pairs (15, at 3 per frame: the fifth frame), and the first check, at 1 s,
    confirms it on the frames since then, one period earlier than a search at the checks."""
    truth, wrong = TRUTH, THREE_METRES_OFF
    aligner = GraphAligner("i", "j", wrong, RELOCALIZING)
    rng = np.random.default_rng(0)
    _feed_concurrent(aligner, rng, 0.4, 1000.0, lambda _: truth)
    assert aligner.trust.candidate is None  # 12 pairs: not enough to contradict the prior yet
    _feed_concurrent(aligner, rng, 0.2, 1000.4, lambda _: truth)
    assert aligner.trust.candidate is not None
    assert aligner.stats.relocalizations == 0
    assert not aligner.estimate(1000.6).coupled
    _feed_concurrent(aligner, rng, 0.5, 1000.6, lambda _: truth)
    assert aligner.stats.relocalizations == 1
    _assert_relocalised_to(aligner, truth)
    assert aligner.estimate(1001.1).coupled


def test_the_startup_search_leaves_a_supported_prior_alone():
    """Concurrent detections that the prior explains: no candidate, and the first check validates it."""
    prior = gtsam.Pose2(2.0, -1.0, 0.5)
    aligner = GraphAligner("i", "j", prior, RELOCALIZING)
    _feed_concurrent(aligner, np.random.default_rng(3), 1.1, 1000.0, lambda _: prior)
    assert aligner.stats.relocalizations == 0
    assert aligner.trust.candidate is None and aligner.trust.validated
    assert aligner.transform.equals(prior, 0.05)


def test_without_confirmation_the_candidate_is_adopted_at_once():
    """relocalization_confirm_support = 0: the paper-style one-shot decision (the same burst relocalises)."""
    prior = gtsam.Pose2(2.0, -1.0, 0.5)
    other = prior.compose(gtsam.Pose2(4.0, 1.0, -0.4))
    config = replace_path(RELOCALIZING, "trust.relocalization_confirm_support", 0)
    aligner = GraphAligner("i", "j", prior, config)
    _feed_concurrent(aligner, np.random.default_rng(1), 1.1, 1000.0, lambda _: other)
    assert aligner.stats.relocalizations == 1
    assert np.linalg.norm(gtsam.Pose2.Logmap(aligner.transform.between(other))[:2]) < 0.05


def test_the_prior_is_coupled_once_a_check_finds_it_uncontested():
    """No evidence either way: before the first check nothing is coupled; after it, the prior is (with
    couple_before_validation), and never without it until the estimate is validated."""
    prior = gtsam.Pose2(2.0, -1.0, 0.5)
    for couple, expected in ((True, True), (False, False)):
        config = replace_path(RELOCALIZING, "trust.couple_before_validation", couple)
        aligner = GraphAligner("i", "j", prior, config)
        rng = np.random.default_rng(2)
        _feed_concurrent(aligner, rng, 0.5, 1000.0, lambda _: None, points=1)
        assert not aligner.estimate(1000.5).coupled
        _feed_concurrent(aligner, rng, 1.0, 1000.5, lambda _: None, points=1)
        assert not aligner.trust.validated
        assert aligner.estimate(1001.5).coupled is expected


def test_provisional_reports_last_until_the_second_check_and_need_a_prior():
    """No evidence either way: j's tracks may be shown provisionally from the first frame until the second
    check (2 s), and never without an initial alignment or with provisional_before_check off."""
    prior = gtsam.Pose2(2.0, -1.0, 0.5)
    aligner = GraphAligner("i", "j", prior, RELOCALIZING)
    rng = np.random.default_rng(2)
    assert aligner.estimate(1000.0).provisional
    _feed_concurrent(aligner, rng, 1.5, 1000.0, lambda _: None, points=1)
    assert aligner.estimate(1001.5).provisional  # after the first check, coupled and still provisional
    _feed_concurrent(aligner, rng, 0.6, 1001.5, lambda _: None, points=1)
    assert not aligner.estimate(1002.1).provisional
    for initial, config in (
        (None, RELOCALIZING),
        (prior, replace_path(RELOCALIZING, "trust.provisional_before_check", False)),
    ):
        assert not GraphAligner("i", "j", initial, config).estimate(1000.0).provisional


def test_a_prior_the_concurrent_detections_contradict_is_not_shown_provisionally():
    """The 3 m error: once the window holds enough pairs to contradict the prior (15, the fifth frame), the
    startup search runs and j's tracks are no longer shown through the prior, candidate or not."""
    aligner = GraphAligner("i", "j", THREE_METRES_OFF, RELOCALIZING)
    rng = np.random.default_rng(0)
    _feed_concurrent(aligner, rng, 0.4, 1000.0, lambda _: TRUTH)
    assert aligner.estimate(1000.4).provisional  # 12 pairs: nothing contradicts the prior yet
    _feed_concurrent(aligner, rng, 0.1, 1000.4, lambda _: TRUTH)
    assert not aligner.estimate(1000.5).provisional
    _feed_concurrent(aligner, rng, 1.0, 1000.5, lambda _: TRUTH)
    assert aligner.stats.relocalizations == 1 and not aligner.estimate(1001.5).provisional


def test_an_untrusted_estimate_reports_the_unknown_prior_covariance():
    """A prior 3 m off: while the estimate is not trusted (before the first check, then while the candidate
    waits) the reported Sigma_i^j adds the unknown-prior covariance, so the prior's error is within the
    95 % bound; the tracker's covariance is the smoother's throughout. Once relocalised, both agree."""
    truth, wrong = TRUTH, THREE_METRES_OFF
    config = AT_CHECKS  # the candidate waits from the first check to the second
    sigmas = config.smoother
    unknown = np.diag(
        [sigmas.unknown_prior_sigma_translation**2] * 2 + [np.radians(sigmas.unknown_prior_sigma_heading_deg) ** 2]
    )
    aligner = GraphAligner("i", "j", wrong, config)
    rng = np.random.default_rng(0)

    def nees(estimate, covariance):
        xi = gtsam.Pose2.Logmap(estimate.transform.between(truth))
        return float(xi @ np.linalg.solve(covariance, xi))

    for seconds, start in ((0.5, 1000.0), (0.6, 1000.5)):  # before the first check, then a candidate waits
        _feed_concurrent(aligner, rng, seconds, start, lambda _: truth)
        estimate = aligner.estimate(start + seconds)
        assert not estimate.coupled
        np.testing.assert_allclose(estimate.covariance, estimate.tracker_covariance + unknown)
        assert nees(estimate, estimate.covariance) < 7.815 < nees(estimate, estimate.tracker_covariance)
    assert aligner.trust.candidate is not None
    _feed_concurrent(aligner, rng, 1.0, 1001.1, lambda _: truth)
    estimate = aligner.estimate(1002.1)
    assert estimate.coupled and aligner.stats.relocalizations == 1
    np.testing.assert_array_equal(estimate.covariance, estimate.tracker_covariance)


def test_registration_leaves_out_exactly_the_detections_the_tracker_already_paired():
    rng = np.random.default_rng(3)
    frames = []
    for k in range(6):
        own, theirs = rng.normal(0, 3, (rng.integers(1, 4), 2)), rng.normal(0, 3, (rng.integers(1, 4), 2))
        covariances = [np.tile(np.eye(2) * (k + 1), (len(points), 1, 1)) for points in (own, theirs)]
        frames.append(DetectionFrame(0.1 * k, own, covariances[0], theirs, covariances[1]))
    # taken: some detections of each side, plus one at a point of another stamp (must not remove anything)
    taken = [(f[0], *f[1][0]) for f in frames[::2]] + [(frames[1][0], *frames[2][1][-1])]
    stamps, points, covariances, frame_ids = untaken_detections(frames, "own", taken)
    expected = [
        (f[0], p, c, i)
        for i, f in enumerate(frames)
        for p, c in zip(f[1], f[2], strict=True)
        if (f[0], *p) not in taken
    ]
    assert len(points) == len(expected) == sum(len(f[1]) for f in frames) - 3
    np.testing.assert_array_equal(points, [e[1] for e in expected])
    np.testing.assert_array_equal(covariances, [e[2] for e in expected])
    np.testing.assert_array_equal(stamps, [e[0] for e in expected])
    np.testing.assert_array_equal(frame_ids, [e[3] for e in expected])
    assert len(untaken_detections(frames, "neighbor", [])[1]) == sum(len(f.neighbor) for f in frames)


def test_registration_leaves_out_neighbour_detections_the_tracker_fused_into_another_track():
    """Robot i sees person A, j sees person B 0.6 m from where A would appear in j's frame (inside the gate,
    and each the other's only candidate). Geometry alone pairs them. When the tracker has fused j's detection
    into a track of its own (it decided the detection is B, not A), registration must not pair it; the
    association-free relocalisation window still receives it."""
    truth = gtsam.Pose2(2.0, -1.0, 0.5)
    noise = np.eye(2) * 0.05**2
    counts = {}
    for fused in (None, np.array([True])):
        aligner = GraphAligner("i", "j", truth, GraphConfig(correspondences=CorrespondenceConfig(use_static=False)))
        for k in range(11):
            stamp = 1000.0 + 0.1 * k
            a = np.array([[3.0, 0.1 * k]])
            b = truth.transformFrom(a[0])[None] + [0.6, 0.0]
            odometry = Odometry("i", stamp, Pose(0, 0, 0), np.eye(3) * 1e-6)
            own, theirs = Sightings(a, noise[None]), Sightings(b, noise[None])
            aligner.update(AlignerInput(stamp, odometry, own=own, neighbor=theirs, neighbor_fused=fused))
        counts[fused is None] = aligner.stats.registered_factors
        assert aligner.trust.window.pairs().possible == 11
    assert counts[True] == 11  # unfused: every frame's pair is registered (the wrong pairing this prevents)
    assert counts[False] == 0


def test_a_fused_mask_that_does_not_match_the_detections_is_rejected():
    aligner = GraphAligner("i", "j", gtsam.Pose2(), GraphConfig())
    noise = np.tile(np.eye(2) * 0.01, (2, 1, 1))
    with pytest.raises(ValueError, match=r"i->j at 5.0: neighbor_fused has shape \(1,\), expected \(2,\)"):
        odometry = Odometry("i", 5.0, Pose(0, 0, 0), np.zeros((3, 3)))
        own, theirs = Sightings(np.zeros((2, 2)), noise), Sightings(np.ones((2, 2)), noise)
        aligner.update(AlignerInput(5.0, odometry, own=own, neighbor=theirs, neighbor_fused=[True]))
