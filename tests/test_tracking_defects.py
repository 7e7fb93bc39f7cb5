"""One test per known defect of the authors' published MOTLEE code, each of which would catch it here.

1. Tracks froze when unobserved: a confirmed track that nobody observes must keep moving with its velocity
   while it coasts.
2. The consensus gain was ``1 / ||M + 1||`` (element-wise +1) instead of Olfati-Saber's ``M / (1 + ||M||_F)``.
3. The information sums u, U were overwritten per neighbour instead of summed over all neighbours.
4. Gating used the negative log-likelihood (which adds ``log det S``) instead of the chi-square quantile of
   the squared Mahalanobis distance: uncertain tracks were gated *tighter* instead of wider.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker, chi2_gate, consensus_gain, kcf_update, mahalanobis_squared

IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
EXACT = dict(rtol=1e-10, atol=1e-12)


def config(**overrides) -> TrackerConfig:
    base = dict(
        own_pose_uncertainty="none",
        confirm_hits=1,
        confirmation="hits",  # these tests count hits (the track score has its own tests)
        gate_probability=0.999,
        track_gate_probability=0.999,
        acceleration_noise=0.5,
        initial_speed_sigma=1.0,
        coast_frames=10,
        kappa=50,
        report_max_coast_std=None,  # these tests read coasting tracks too
    )
    base.update(overrides)
    return TrackerConfig(**base)


def cv_model(dt, q):
    a = np.eye(4)
    a[0, 2] = a[1, 3] = dt
    q1 = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    big_q = np.zeros((4, 4))
    big_q[np.ix_([0, 2], [0, 2])] = q1
    big_q[np.ix_([1, 3], [1, 3])] = q1
    return a, big_q


def det(point, cov):
    return Detection("person", np.asarray(point, dtype=float), np.asarray(cov, dtype=float))


def begin_all(trackers, stamp, detections):
    for t in trackers:
        t.begin_frame(stamp, IDENTITY, ZERO3, detections.get(t.robot, ()))


def exchange_all(trackers):
    inbox = {t.robot: [] for t in trackers}
    for t in trackers:
        for other in trackers:
            if other is not t:
                inbox[other.robot].append(t.exchange_for(other.robot, IDENTITY, ZERO3))
    return inbox


def step_team(trackers, stamp, detections):
    begin_all(trackers, stamp, detections)
    inbox = exchange_all(trackers)
    for t in trackers:
        t.fuse(inbox[t.robot])


# --------------------------------------------------------------------------------------------- 1. freezing


def test_unobserved_confirmed_track_keeps_moving_while_it_coasts():
    cfg = config(coast_frames=10)
    dt = 0.1
    velocity = np.array([1.0, 0.5])
    r = np.eye(2) * 0.01**2
    tracker = KCFTracker("alpha", cfg)
    for k in range(30):  # learn the velocity from exact detections
        tracker.begin_frame(k * dt, IDENTITY, ZERO3, [det(velocity * k * dt, r)])
        tracker.fuse([])
    (track,) = tracker.confirmed_tracks()
    np.testing.assert_allclose(track.velocity, velocity, atol=0.02)
    previous = track
    for m in range(1, cfg.coast_frames):  # nobody observes it; it is still reported while it coasts
        tracker.begin_frame((29 + m) * dt, IDENTITY, ZERO3, [])
        tracker.fuse([])
        (track,) = tracker.confirmed_tracks()
        assert track.id == previous.id
        np.testing.assert_allclose(track.position, previous.position + dt * previous.velocity, **EXACT)
        np.testing.assert_allclose(track.velocity, previous.velocity, **EXACT)
        assert np.trace(track.covariance) > np.trace(previous.covariance)  # and grows more uncertain
        previous = track
    # it went on to where the object is (0.9 s of coasting at ~1.1 m/s)
    np.testing.assert_allclose(track.position, velocity * (29 + cfg.coast_frames - 1) * dt, atol=0.05)


def test_track_coasts_in_a_team_when_nobody_observes_it():
    """Alpha's track, adopted by bravo; then neither observes it: both robots' copies move on."""
    cfg = config(coast_frames=10)
    dt = 0.1
    velocity = np.array([-0.8, 0.3])
    r = np.eye(2) * 0.02**2
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(20):
        step_team(team, k * dt, {"alpha": [det(velocity * k * dt, r)]})
    start = {t.robot: t.confirmed_tracks()[0].position for t in team}
    for k in range(20, 25):
        step_team(team, k * dt, {})
    for t in team:
        (track,) = t.confirmed_tracks()
        assert track.id == "alpha.0"
        np.testing.assert_allclose(track.position - start[t.robot], 5 * dt * velocity, atol=0.03)


def test_kcf_update_leaves_an_unobserved_prior_unchanged():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(2, 4))
    a = rng.normal(size=(2, 4, 4))
    covs = a @ np.swapaxes(a, 1, 2) + np.eye(4)
    post, post_cov = kcf_update(states, covs, np.zeros((2, 2)), np.zeros((2, 2, 2)), None)
    np.testing.assert_array_equal(post, states)
    np.testing.assert_array_equal(post_cov, covs)


# --------------------------------------------------------------------------------------------- 2. consensus gain


def test_consensus_gain_is_m_over_one_plus_frobenius_norm():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 4, 4)) * rng.uniform(0.01, 0.5, size=(5, 1, 1))  # track covariances
    m = a @ np.swapaxes(a, 1, 2)
    gain = consensus_gain(m)
    for mk, gk in zip(m, gain, strict=True):
        np.testing.assert_allclose(gk, mk / (1.0 + np.linalg.norm(mk, "fro")), rtol=1e-13)
        # the published code's 1 / ||M + 1|| (element-wise +1: ~1/4 for small M) is a different matrix
        wrong = mk / np.linalg.norm(mk + 1.0)
        assert np.linalg.norm(gk - wrong) > 0.1 * np.linalg.norm(gk)
    # hand-checked case: M = diag(3, 4, 0, 0) has ||M||_F = 5, so the gain is M / 6
    np.testing.assert_allclose(consensus_gain(np.diag([3.0, 4.0, 0.0, 0.0])[None])[0], np.diag([0.5, 4 / 6, 0, 0]))


def test_two_robot_consensus_term_uses_the_olfati_saber_gain():
    """Two robots whose priors on one object disagree: each posterior is the information update plus
    M / (1 + ||M||_F) (x_j^+ - x_i^+), computed here by hand from the priors and the measurements."""
    cfg = config(track_gate_probability=0.999999)
    dt = 0.1
    r = {"alpha": np.diag([0.2, 0.1]) ** 2, "bravo": np.diag([0.1, 0.25]) ** 2}
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    # different first detections: the two tracks start 0.4 m apart and are mapped onto each other
    step_team(team, 0.0, {"alpha": [det([0.0, 0.0], r["alpha"])], "bravo": [det([0.3, -0.25], r["bravo"])]})
    rng = np.random.default_rng(4)
    checked = 0
    for k in range(1, 6):
        truth = np.array([0.1 * k, 0.05 * k])
        zs = {n: truth + rng.normal(size=2) * np.sqrt(np.diag(r[n])) for n in r}
        begin_all(team, k * dt, {n: [det(zs[n], r[n])] for n in r})
        priors = {t.robot: (t.bank.states[0].copy(), t.bank.covariances[0].copy()) for t in team}
        inbox = exchange_all(team)
        for t in team:
            t.fuse(inbox[t.robot])
        w = sum(np.linalg.solve(r[n], zs[n]) for n in r)
        big_w = sum(np.linalg.inv(r[n]) for n in r)
        for t, other in ((team[0], "bravo"), (team[1], "alpha")):
            x_prior, p_prior = priors[t.robot]
            m = np.linalg.inv(np.linalg.inv(p_prior) + H.T @ big_w @ H)
            disagreement = priors[other][0] - x_prior
            local = x_prior + m @ H.T @ (w - big_w @ x_prior[:2])
            expected = local + m / (1.0 + np.linalg.norm(m, "fro")) @ disagreement
            wrong = local + m / np.linalg.norm(m + 1.0) @ disagreement
            (track,) = t.confirmed_tracks()
            state = np.concatenate([track.position, track.velocity])
            np.testing.assert_allclose(state, expected, **EXACT, err_msg=f"{t.robot}, frame {k}")
            np.testing.assert_allclose(track.covariance, m, **EXACT)
            # the consensus term is large enough here for the test to tell the two gains apart
            if np.linalg.norm(expected - wrong) > 1e-6:
                checked += 1
            assert np.linalg.norm(expected - local) > 1e-6
    assert checked >= 6


def test_consensus_pulls_disagreeing_robots_together():
    """With consensus the two robots' estimates of one object agree better than without."""

    def disagreement(consensus: bool) -> float:
        cfg = config(consensus=consensus, track_gate_probability=0.999999)
        r = np.eye(2) * 0.2**2
        team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
        step_team(team, 0.0, {"alpha": [det([0.0, 0.0], r)], "bravo": [det([0.4, 0.0], r)]})
        for k in range(1, 4):  # nobody observes: only consensus can reduce the gap
            step_team(team, 0.1 * k, {})
        a, b = (np.concatenate([t.confirmed_tracks()[0].position, t.confirmed_tracks()[0].velocity]) for t in team)
        return float(np.linalg.norm(a - b))

    with_consensus, without = disagreement(True), disagreement(False)
    assert without == pytest.approx(0.4, abs=1e-9)  # no information: nothing moves them together
    assert with_consensus < 0.9 * without


# --------------------------------------------------------------------------------------------- 3. information sums


def test_information_is_summed_over_all_neighbours():
    """Three robots observe one track: for each robot, posterior information = prior information + the sum
    of everyone's measurement information (with consensus off, for the information vector too)."""
    cfg = config(consensus=False, track_gate_probability=0.999999)
    dt = 0.1
    names = ("alpha", "bravo", "charlie")
    r = {n: np.diag(s) ** 2 for n, s in zip(names, ([0.1, 0.2], [0.3, 0.1], [0.15, 0.15]), strict=True)}
    team = [KCFTracker(n, cfg) for n in names]
    step_team(team, 0.0, {n: [det([0.05 * i, -0.05 * i], r[n])] for i, n in enumerate(names)})
    rng = np.random.default_rng(8)
    for k in range(1, 8):
        zs = {n: np.array([0.1 * k, 0.0]) + rng.normal(size=2) * 0.1 for n in names}
        begin_all(team, k * dt, {n: [det(zs[n], r[n])] for n in names})
        priors = {t.robot: (t.bank.states[0].copy(), t.bank.covariances[0].copy()) for t in team}
        inbox = exchange_all(team)
        for t in team:
            t.fuse(inbox[t.robot])
        terms = {n: H.T @ np.linalg.inv(r[n]) @ H for n in names}
        vectors = {n: H.T @ np.linalg.solve(r[n], zs[n]) for n in names}
        for t in team:
            x_prior, p_prior = priors[t.robot]
            (track,) = t.confirmed_tracks()
            x_post = np.concatenate([track.position, track.velocity])
            info_post = np.linalg.inv(track.covariance)
            info_prior = np.linalg.inv(p_prior)
            np.testing.assert_allclose(info_post - info_prior, sum(terms.values()), rtol=1e-8, atol=1e-6)
            np.testing.assert_allclose(
                info_post @ x_post, info_prior @ x_prior + sum(vectors.values()), rtol=1e-8, atol=1e-6
            )
            # overwriting (own + last neighbour only) would miss a whole robot's information
            for n in names:
                assert np.linalg.norm(terms[n]) > 10.0


# --------------------------------------------------------------------------------------------- 4. gating


def nll(d2: float, s: np.ndarray) -> float:
    """Negative log-likelihood of a 2-D Gaussian innovation with squared Mahalanobis distance d2."""
    return 0.5 * d2 + 0.5 * np.log(np.linalg.det(2 * np.pi * s))


def test_mahalanobis_cost_is_the_squared_distance_not_the_likelihood():
    rng = np.random.default_rng(3)
    z = rng.normal(size=(3, 2))
    x = rng.normal(size=(2, 2))
    r = np.stack([np.eye(2) * s for s in (0.1, 1.0, 10.0)])
    p = np.stack([np.diag([0.5, 2.0]), np.eye(2) * 100.0])
    costs = mahalanobis_squared(z, r, x, p)
    for m in range(3):
        for n in range(2):
            d = z[m] - x[n]
            np.testing.assert_allclose(costs[m, n], d @ np.linalg.solve(r[m] + p[n], d), rtol=1e-12)


def coasting_tracker(frames_unobserved: int):
    """A confirmed track started at the origin, then unobserved: its position uncertainty has grown."""
    cfg = config(coast_frames=100, kappa=200, max_position_std=50.0)
    r = np.eye(2) * 0.05**2
    tracker = KCFTracker("alpha", cfg)
    tracker.begin_frame(0.0, IDENTITY, ZERO3, [det([0.0, 0.0], r)])
    tracker.fuse([])
    for k in range(1, frames_unobserved + 1):
        tracker.begin_frame(0.1 * k, IDENTITY, ZERO3, [])
        tracker.fuse([])
    return tracker, r


@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_uncertain_track_admits_a_measurement_an_nll_gate_would_reject(fraction):
    """After 2 s of coasting (position sigma ~2 m), a measurement at d^2 = fraction * gate is admitted to the
    track; its NLL exceeds the NLL gate calibrated to the chi-square gate at a fresh track's S."""
    frames = 20
    tracker, r = coasting_tracker(frames)
    cfg = tracker.config
    gate = chi2_gate(cfg.gate_probability)
    # predicted state at the next frame, from the textbook model (start: x = 0, P = diag(R, s^2 I))
    p0 = np.zeros((4, 4))
    p0[:2, :2] = r
    p0[2, 2] = p0[3, 3] = cfg.initial_speed_sigma**2
    a, q = cv_model(0.1 * (frames + 1), cfg.acceleration_noise**2)
    p_pred = a @ p0 @ a.T + q
    s = p_pred[:2, :2] + r
    values, vectors = np.linalg.eigh(s)
    offset = vectors[:, 1] * np.sqrt(fraction * gate * values[1])
    assert np.linalg.norm(offset) > 3.0  # metres away: a fixed-distance or NLL gate would drop it
    d2 = offset @ np.linalg.solve(s, offset)
    s_fresh = 2 * r  # a well-tracked pair: P_pos ~ R
    nll_gate = nll(gate, s_fresh)
    assert nll(d2, s) > nll_gate  # the NLL gate would reject this pair

    track_id = tracker.bank.ids[0]
    tracker.begin_frame(0.1 * (frames + 1), IDENTITY, ZERO3, [det(offset, r)])
    tracker.fuse([])
    assert tracker.bank.ids == [track_id]  # admitted: no new track
    assert tracker.bank.staleness[0] == 0
    np.testing.assert_allclose(tracker.bank.states[0, :2], offset, atol=0.05)  # and it moved there


def test_uncertain_track_still_rejects_beyond_the_chi_square_gate():
    frames = 20
    tracker, r = coasting_tracker(frames)
    cfg = tracker.config
    gate = chi2_gate(cfg.gate_probability)
    p0 = np.zeros((4, 4))
    p0[:2, :2] = r
    p0[2, 2] = p0[3, 3] = cfg.initial_speed_sigma**2
    a, q = cv_model(0.1 * (frames + 1), cfg.acceleration_noise**2)
    s = (a @ p0 @ a.T + q)[:2, :2] + r
    values, vectors = np.linalg.eigh(s)
    offset = vectors[:, 0] * np.sqrt(1.1 * gate * values[0])
    tracker.begin_frame(0.1 * (frames + 1), IDENTITY, ZERO3, [det(offset, r)])
    tracker.fuse([])
    assert len(tracker.bank) == 2  # the detection started a new track
    assert tracker.bank.staleness[0] == frames + 1
