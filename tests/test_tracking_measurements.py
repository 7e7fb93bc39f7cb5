"""Measurement transforms of the tracker (paper Sec. III-B), checked against numerical Jacobians.

* head to tail (eq. 1): ``z~_i = T_i z_i``, ``R~_i = F Sigma_i F^T + G R G^T``;
* tail to tail (eqs. 2-3): ``z~_j = T_i^j z~_i``, ``R~_j = J R~_i J^T + K Sigma_i^j K^T``;
* track states through an uncertain alignment (positions by T, velocities by R);
* the information form and the drift history used for "recent" own-pose uncertainty.

Perturbations are right perturbations ``T Exp(xi)``; the Jacobians are central differences.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.geometry import compose_covariance, right_to_left_covariance
from motlee_graph.tracking.measurements import (
    DriftHistory,
    information_form,
    to_local_frame,
    to_neighbor_frame,
    transform_tracks,
)

STEP = 1e-6


def random_pose(rng) -> gtsam.Pose2:
    x, y = rng.uniform(-15.0, 15.0, size=2)
    return gtsam.Pose2(float(x), float(y), float(rng.uniform(-np.pi, np.pi)))


def random_spd(rng, n, scale=1.0):
    a = rng.normal(size=(n, n)) * scale
    return a @ a.T + np.eye(n) * 0.05 * scale**2


def exp(xi) -> gtsam.Pose2:
    return gtsam.Pose2.Expmap(np.asarray(xi, dtype=float))


def numerical_jacobian(f, x0, step=STEP):
    x0 = np.asarray(x0, dtype=float)
    f0 = np.asarray(f(x0)).ravel()
    jac = np.zeros((f0.size, x0.size))
    for k in range(x0.size):
        dx = np.zeros_like(x0)
        dx[k] = step
        jac[:, k] = (np.asarray(f(x0 + dx)).ravel() - np.asarray(f(x0 - dx)).ravel()) / (2 * step)
    return jac


def block_diag(*blocks):
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    k = 0
    for b in blocks:
        m = b.shape[0]
        out[k : k + m, k : k + m] = b
        k += m
    return out


@pytest.mark.parametrize("seed", range(5))
def test_head_to_tail_and_tail_to_tail_match_numerical_jacobians(seed):
    rng = np.random.default_rng(seed)
    odometry = random_pose(rng)
    sigma_i = random_spd(rng, 3, 0.1)  # odometry covariance Sigma_i
    alignment = random_pose(rng)
    sigma_ij = random_spd(rng, 3, 0.05)  # alignment covariance Sigma_i^j
    z_body = rng.uniform(-6.0, 6.0, size=(3, 2))
    r_body = np.stack([random_spd(rng, 2, 0.2) for _ in z_body])

    z_i, r_i = to_local_frame(odometry, sigma_i, z_body, r_body)
    z_j, r_j = to_neighbor_frame(alignment, sigma_ij, z_i, r_i)
    for n in range(len(z_body)):
        # eq. 1: z~_i(xi, v) = (T_i Exp(xi)) (z + v)
        head = numerical_jacobian(
            lambda v, n=n: odometry.compose(exp(v[:3])).transformFrom(z_body[n] + v[3:]), np.zeros(5)
        )
        f, g = head[:, :3], head[:, 3:]
        np.testing.assert_allclose(z_i[n], odometry.transformFrom(z_body[n]), atol=1e-12)
        np.testing.assert_allclose(r_i[n], f @ sigma_i @ f.T + g @ r_body[n] @ g.T, rtol=1e-6, atol=1e-9)
        # eqs. 2-3: z~_j(xi, w) = (T_i^j Exp(xi)) (z~_i + w)
        tail = numerical_jacobian(
            lambda v, n=n: alignment.compose(exp(v[:3])).transformFrom(z_i[n] + v[3:]), np.zeros(5)
        )
        k, j = tail[:, :3], tail[:, 3:]
        np.testing.assert_allclose(z_j[n], alignment.transformFrom(z_i[n]), atol=1e-12)
        np.testing.assert_allclose(r_j[n], j @ r_i[n] @ j.T + k @ sigma_ij @ k.T, rtol=1e-6, atol=1e-9)
        # the chain as one map of (xi_i, v, xi_ij) with independent errors
        chain = numerical_jacobian(
            lambda v, n=n: alignment.compose(exp(v[5:])).transformFrom(
                odometry.compose(exp(v[:3])).transformFrom(z_body[n] + v[3:5])
            ),
            np.zeros(8),
        )
        joint = block_diag(sigma_i, r_body[n], sigma_ij)
        np.testing.assert_allclose(r_j[n], chain @ joint @ chain.T, rtol=1e-6, atol=1e-9)
    for cov in (r_i, r_j):
        np.testing.assert_array_equal(cov, np.swapaxes(cov, 1, 2))
        assert np.linalg.eigvalsh(cov).min() > 0


def test_head_to_tail_without_pose_covariance_is_sensor_noise_only():
    rng = np.random.default_rng(9)
    odometry = random_pose(rng)
    z = rng.normal(size=(2, 2))
    r = np.stack([random_spd(rng, 2) for _ in z])
    _, r_none = to_local_frame(odometry, None, z, r)
    _, r_full = to_local_frame(odometry, random_spd(rng, 3, 0.1), z, r)
    rot = odometry.rotation().matrix()
    np.testing.assert_allclose(r_none, rot @ r @ rot.T, atol=1e-12)
    # the pose term only adds uncertainty
    assert np.linalg.eigvalsh(r_full - r_none).min() > 0


@pytest.mark.parametrize("seed", range(5))
def test_transform_tracks_matches_numerical_jacobians(seed):
    """State x_j = (T Exp(xi) p, R(theta + xi_theta) v): P_j = J4 P J4^T + K4 Sigma K4^T with the full
    numerical Jacobians (the heading error rotates the velocity too)."""
    rng = np.random.default_rng(50 + seed)
    alignment = random_pose(rng)
    sigma = random_spd(rng, 3, 0.05)
    states = rng.normal(size=(4, 4)) * [6.0, 6.0, 1.5, 1.5]
    covs = np.stack([random_spd(rng, 4, 0.3) for _ in states])
    out_states, out_covs = transform_tracks(alignment, sigma, states, covs)

    def mapped(v, x):
        pose = alignment.compose(exp(v[:3]))
        s = x + v[3:]
        return np.concatenate([pose.transformFrom(s[:2]), pose.rotation().rotate(s[2:])])

    for x, p, x_out, p_out in zip(states, covs, out_states, out_covs, strict=True):
        np.testing.assert_allclose(x_out, mapped(np.zeros(7), x), atol=1e-12)
        jac = numerical_jacobian(lambda v, x=x: mapped(v, x), np.zeros(7))
        k4, j4 = jac[:, :3], jac[:, 3:]
        expected = j4 @ p @ j4.T + k4 @ sigma @ k4.T
        np.testing.assert_allclose(p_out, expected, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(p_out, p_out.T, atol=0)
        assert np.linalg.eigvalsh(p_out).min() > 0

    # an exact alignment only rotates the covariance
    _, exact = transform_tracks(alignment, None, states, covs)
    rot = alignment.rotation().matrix()
    j4 = block_diag(rot, rot)
    np.testing.assert_allclose(exact, j4 @ covs @ j4.T, atol=1e-12)


def test_transform_tracks_round_trip_with_inverse_alignment():
    rng = np.random.default_rng(3)
    alignment = random_pose(rng)
    states = rng.normal(size=(3, 4))
    covs = np.stack([random_spd(rng, 4) for _ in states])
    there, there_cov = transform_tracks(alignment, None, states, covs)
    back, back_cov = transform_tracks(alignment.inverse(), None, there, there_cov)
    np.testing.assert_allclose(back, states, atol=1e-12)
    np.testing.assert_allclose(back_cov, covs, atol=1e-12)


def test_transform_tracks_of_no_tracks():
    states, covs = transform_tracks(gtsam.Pose2(1, 2, 3), np.eye(3), np.zeros((0, 4)), np.zeros((0, 4, 4)))
    assert states.shape == (0, 4) and covs.shape == (0, 4, 4)


def test_information_form_is_the_inverse():
    rng = np.random.default_rng(21)
    points = rng.normal(size=(6, 2)) * 5
    covs = np.stack([random_spd(rng, 2, s) for s in (0.01, 0.1, 1.0, 3.0, 10.0, 0.3)])
    vectors, matrices = information_form(points, covs)
    for z, r, u, big_u in zip(points, covs, vectors, matrices, strict=True):
        np.testing.assert_allclose(big_u @ r, np.eye(2), atol=1e-10)
        np.testing.assert_allclose(big_u, np.linalg.inv(r), rtol=1e-10)
        np.testing.assert_allclose(u, np.linalg.solve(r, z), rtol=1e-10, atol=1e-12)
        # back from information form
        np.testing.assert_allclose(np.linalg.solve(big_u, u), z, rtol=1e-10, atol=1e-10)


def test_drift_history_returns_the_growth_over_the_horizon():
    """With odometry T_k = T_{k-1} D_k and Sigma_k grown by compose_covariance, the drift over the horizon is
    Sigma_L(t) - Sigma_L(t - horizon) = sum of Ad(T_m) Sigma_e,m Ad(T_m)^T over the steps in the window."""
    rng = np.random.default_rng(77)
    dt, horizon = 0.125, 1.0  # exact binary fractions: stamps land on the horizon exactly
    steps_in_horizon = int(horizon / dt)
    history = DriftHistory(horizon)
    pose = random_pose(rng)
    sigma = random_spd(rng, 3, 0.05)
    growth: list[np.ndarray] = []  # Ad(T_k) Sigma_e Ad(T_k)^T of step k
    first_local = right_to_left_covariance(pose, sigma)
    out = history.update(0.0, pose, sigma)
    np.testing.assert_allclose(out, 0.0, atol=1e-12)  # no history yet: no drift
    for k in range(1, 30):
        step = gtsam.Pose2(*(rng.normal(size=3) * [0.2, 0.05, 0.1]))
        sigma_e = random_spd(rng, 3, 0.01)
        pose, sigma = compose_covariance(pose, sigma, step, sigma_e)
        ad = pose.AdjointMap()
        growth.append(ad @ sigma_e @ ad.T)
        out = history.update(k * dt, pose, sigma)
        window = growth[-steps_in_horizon:]
        expected = sum(window)
        scale = np.abs(expected).max()
        np.testing.assert_allclose(out, expected, atol=1e-9 * max(scale, 1.0) + 1e-10, err_msg=f"step {k}")
        if k < steps_in_horizon:
            # before a whole horizon has passed, the reference is the first reading
            np.testing.assert_allclose(out, right_to_left_covariance(pose, sigma) - first_local, atol=1e-9)
        np.testing.assert_allclose(out, out.T, atol=0)
        assert np.linalg.eigvalsh(out).min() >= -1e-12
    # the drift over the horizon is less than the total growth since the start
    total = right_to_left_covariance(pose, sigma) - first_local
    assert np.linalg.eigvalsh(total - out).min() > 0


def test_tracker_exchange_carries_head_to_tail_then_tail_to_tail_information():
    """A KCFTracker with own_pose_uncertainty "full": the exchange for a neighbour holds R~_j^-1 z~_j and
    R~_j^-1 with R~_j from the two numerical Jacobians, the sender-frame measurement with its sensor noise
    G R G^T only, and the prior mapped by the alignment."""
    from motlee_graph.config import TrackerConfig
    from motlee_graph.io.messages import Detection
    from motlee_graph.tracking import KCFTracker

    rng = np.random.default_rng(61)
    odometry = gtsam.Pose2(2.0, -1.0, 0.8)
    sigma_i = random_spd(rng, 3, 0.05)
    alignment = gtsam.Pose2(-3.0, 4.0, -1.9)
    sigma_ij = random_spd(rng, 3, 0.03)
    r_body = random_spd(rng, 2, 0.1)
    z_body = np.array([3.0, 1.5])
    cfg = TrackerConfig(own_pose_uncertainty="full", confirm_hits=1)
    tracker = KCFTracker("alpha", cfg)
    tracker.begin_frame(0.0, odometry, sigma_i, [Detection("person", z_body, r_body)])
    tracker.fuse([])  # starts the track at the first detection
    z = z_body + np.array([0.01, 0.0])
    tracker.begin_frame(0.1, odometry, sigma_i, [Detection("person", z, r_body)])
    message = tracker.exchange_for("bravo", alignment, sigma_ij)

    head = numerical_jacobian(lambda v: odometry.compose(exp(v[:3])).transformFrom(z + v[3:]), np.zeros(5))
    z_i = odometry.transformFrom(z)
    r_i = head[:, :3] @ sigma_i @ head[:, :3].T + head[:, 3:] @ r_body @ head[:, 3:].T
    tail = numerical_jacobian(lambda v: alignment.compose(exp(v[:3])).transformFrom(z_i + v[3:]), np.zeros(5))
    z_j = alignment.transformFrom(z_i)
    r_j = tail[:, :3] @ sigma_ij @ tail[:, :3].T + tail[:, 3:] @ r_i @ tail[:, 3:].T
    assert message.observed.tolist() == [True]
    np.testing.assert_allclose(message.info_matrices[0], np.linalg.inv(r_j), rtol=1e-6)
    np.testing.assert_allclose(message.info_vectors[0], np.linalg.solve(r_j, z_j), rtol=1e-6)
    np.testing.assert_allclose(message.measurements[0], z_i, atol=1e-12)
    g = head[:, 3:]
    np.testing.assert_allclose(message.measurement_covariances[0], g @ r_body @ g.T, rtol=1e-6, atol=1e-12)
    states, covs = transform_tracks(alignment, sigma_ij, tracker.bank.states, tracker.bank.covariances)
    np.testing.assert_allclose(message.states, states, atol=1e-12)
    np.testing.assert_allclose(message.covariances, covs, atol=1e-12)


def test_tracker_exchange_as_bias_carries_the_alignment_error_apart():
    """alignment_error "bias": the information holds R~_j = J R~_i J^T alone, and the loadings Lambda = K L
    give back the tail-to-tail term, Lambda Lambda^T = K Sigma_i^j K^T (K by numerical differentiation)."""
    from motlee_graph.config import TrackerConfig
    from motlee_graph.io.messages import Detection
    from motlee_graph.tracking import KCFTracker

    rng = np.random.default_rng(62)
    odometry = gtsam.Pose2(1.0, 0.5, -0.4)
    sigma_i = random_spd(rng, 3, 0.05)
    alignment = gtsam.Pose2(2.0, -3.0, 2.2)
    sigma_ij = random_spd(rng, 3, 0.03)
    r_body = random_spd(rng, 2, 0.1)
    z = np.array([2.5, -1.0])
    tracker = KCFTracker("alpha", TrackerConfig(own_pose_uncertainty="full", confirm_hits=1))
    tracker.begin_frame(0.0, odometry, sigma_i, [Detection("person", z, r_body)])
    tracker.fuse([])
    tracker.begin_frame(0.1, odometry, sigma_i, [Detection("person", z, r_body)])
    white = tracker.exchange_for("bravo", alignment, sigma_ij)  # "auto": white for an estimate not smoothed
    biased = tracker.exchange_for("bravo", alignment, sigma_ij, smoothed=True)  # "auto": bias

    head = numerical_jacobian(lambda v: odometry.compose(exp(v[:3])).transformFrom(z + v[3:]), np.zeros(5))
    z_i = odometry.transformFrom(z)
    r_i = head[:, :3] @ sigma_i @ head[:, :3].T + head[:, 3:] @ r_body @ head[:, 3:].T
    tail = numerical_jacobian(lambda v: alignment.compose(exp(v[:3])).transformFrom(z_i + v[3:]), np.zeros(5))
    r_j = tail[:, 3:] @ r_i @ tail[:, 3:].T
    loading = biased.bias_loadings[0]
    np.testing.assert_allclose(biased.info_matrices[0], np.linalg.inv(r_j), rtol=1e-6)
    np.testing.assert_allclose(biased.info_vectors[0], np.linalg.solve(r_j, alignment.transformFrom(z_i)), rtol=1e-6)
    np.testing.assert_allclose(loading @ loading.T, tail[:, :3] @ sigma_ij @ tail[:, :3].T, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(white.info_matrices[0]), r_j + loading @ loading.T, rtol=1e-6)
    # the priors travel the same way under either treatment
    np.testing.assert_array_equal(biased.states, white.states)
    np.testing.assert_array_equal(biased.covariances, white.covariances)
    assert white.bias_loadings is None


def test_tracker_recent_own_pose_uncertainty_adds_the_drift_over_the_horizon():
    """own_pose_uncertainty "recent": R~_i = G R G^T + J Q J^T with Q the local frame's drift over the
    horizon (DriftHistory) and J = d p_L / d delta (a world-fixed point seen from a drifting local frame)."""
    from motlee_graph.config import TrackerConfig
    from motlee_graph.geometry import landmark_drift_jacobian
    from motlee_graph.io.messages import Detection
    from motlee_graph.tracking import KCFTracker

    rng = np.random.default_rng(62)
    horizon, dt = 0.5, 0.125
    cfg = TrackerConfig(own_pose_uncertainty="recent", pose_uncertainty_horizon=horizon, confirm_hits=1)
    tracker = KCFTracker("alpha", cfg)
    reference = DriftHistory(horizon)
    pose, sigma = gtsam.Pose2(1.0, 2.0, 0.3), random_spd(rng, 3, 0.02)
    r_body = random_spd(rng, 2, 0.1)
    z_body = np.array([2.0, 0.5])
    for k in range(12):
        if k:
            pose, sigma = compose_covariance(pose, sigma, gtsam.Pose2(0.1, 0.0, 0.05), random_spd(rng, 3, 0.01))
        drift = reference.update(k * dt, pose, sigma)
        tracker.begin_frame(k * dt, pose, sigma, [Detection("person", z_body, r_body)])
        message = tracker.exchange_for("bravo", gtsam.Pose2(), None)
        tracker.fuse([])
        if k == 0:
            continue  # the first detection starts the track
        p_local = pose.transformFrom(z_body)
        rot = pose.rotation().matrix()
        jac = landmark_drift_jacobian(p_local[None])[0]
        numeric = numerical_jacobian(lambda d, p=p_local: exp(d).transformTo(p), np.zeros(3))
        np.testing.assert_allclose(jac, numeric, atol=1e-7)
        expected = rot @ r_body @ rot.T + jac @ drift @ jac.T
        np.testing.assert_allclose(np.linalg.inv(message.info_matrices[0]), expected, rtol=1e-9, err_msg=f"{k}")
        if k * dt > horizon:
            assert np.abs(jac @ drift @ jac.T).max() > 1e-4  # the drift term is really there
