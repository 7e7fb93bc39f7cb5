"""SE(2) Jacobians and covariance propagation of ``motlee_graph.geometry``.

Every closed-form Jacobian is checked twice: against gtsam.Pose2's own Jacobians (``transformFrom``,
``transformTo``, ``compose``, ``AdjointMap``) and against central-difference derivatives with *right*
perturbations ``T * Exp(xi)`` (the GTSAM convention the code documents). Covariance outputs must be
symmetric positive semi-definite, and a Monte-Carlo run checks the first-order covariance of ``T p``.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.geometry import (
    compose_covariance,
    covariance_sqrt,
    landmark_drift_jacobian,
    left_to_right_covariance,
    local_frame_drift,
    pose_jacobians,
    right_to_left_covariance,
    rotation,
    transform_points,
    transform_points_with_covariance,
    transform_state,
)

STEP = 1e-6  # central-difference step
JAC_TOL = 1e-7  # central differences of smooth maps at this step are good to ~1e-9


def random_pose(rng: np.random.Generator) -> gtsam.Pose2:
    x, y = rng.uniform(-20.0, 20.0, size=2)
    return gtsam.Pose2(float(x), float(y), float(rng.uniform(-np.pi, np.pi)))


def random_spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(n, n)) * scale
    return a @ a.T + np.eye(n) * 0.05 * scale**2


def exp(xi) -> gtsam.Pose2:
    return gtsam.Pose2.Expmap(np.asarray(xi, dtype=float))


def numerical_jacobian(f, x0: np.ndarray, step: float = STEP) -> np.ndarray:
    """Central-difference Jacobian of a vector function f at x0."""
    x0 = np.asarray(x0, dtype=float)
    f0 = np.asarray(f(x0), dtype=float)
    jac = np.zeros((f0.size, x0.size))
    for k in range(x0.size):
        dx = np.zeros_like(x0)
        dx[k] = step
        jac[:, k] = (np.asarray(f(x0 + dx)) - np.asarray(f(x0 - dx))).ravel() / (2 * step)
    return jac


def gtsam_point_jacobians(pose: gtsam.Pose2, point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h1 = np.zeros((2, 3), order="F")
    h2 = np.zeros((2, 2), order="F")
    q = pose.transformFrom(np.asarray(point, dtype=float), h1, h2)
    return np.asarray(q), h1, h2


def assert_spd(matrices: np.ndarray, tol: float = 1e-12) -> None:
    matrices = np.asarray(matrices).reshape((-1, *np.shape(matrices)[-2:]))
    np.testing.assert_array_equal(matrices, np.swapaxes(matrices, -1, -2))  # exactly symmetric
    assert np.linalg.eigvalsh(matrices).min() >= -tol


SEEDS = range(6)


@pytest.mark.parametrize("seed", SEEDS)
def test_pose_jacobians_match_gtsam_and_numerical(seed):
    rng = np.random.default_rng(seed)
    pose = random_pose(rng)
    points = rng.uniform(-10.0, 10.0, size=(5, 2))
    jac = pose_jacobians(rotation(pose.theta()), points)
    assert jac.shape == (5, 2, 3)
    for p, j in zip(points, jac, strict=True):
        _, h1, _ = gtsam_point_jacobians(pose, p)
        np.testing.assert_allclose(j, h1, atol=1e-12)
        numeric = numerical_jacobian(lambda xi, p=p: pose.compose(exp(xi)).transformFrom(p), np.zeros(3))
        np.testing.assert_allclose(j, numeric, atol=JAC_TOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_transform_points_with_covariance_matches_gtsam_and_numerical(seed):
    rng = np.random.default_rng(100 + seed)
    pose = random_pose(rng)
    sigma_pose = random_spd(rng, 3, 0.1)
    points = rng.uniform(-10.0, 10.0, size=(4, 2))
    point_covs = np.stack([random_spd(rng, 2, 0.3) for _ in points])
    q, cov = transform_points_with_covariance(pose, sigma_pose, points, point_covs)
    np.testing.assert_allclose(transform_points(pose, points), q, atol=1e-12)
    for p, c, q_n, cov_n in zip(points, point_covs, q, cov, strict=True):
        q_ref, h1, h2 = gtsam_point_jacobians(pose, p)
        np.testing.assert_allclose(q_n, q_ref, atol=1e-12)
        np.testing.assert_allclose(cov_n, h1 @ sigma_pose @ h1.T + h2 @ c @ h2.T, rtol=1e-12, atol=1e-12)
        # numerically: q(xi, n) = (T Exp(xi)) (p + n)
        f = lambda v, p=p: pose.compose(exp(v[:3])).transformFrom(p + v[3:])  # noqa: E731
        jac = numerical_jacobian(f, np.zeros(5))
        joint = np.zeros((5, 5))
        joint[:3, :3] = sigma_pose
        joint[3:, 3:] = c
        np.testing.assert_allclose(cov_n, jac @ joint @ jac.T, rtol=1e-6, atol=1e-9)
    assert_spd(cov)


def test_transform_points_with_exact_pose_rotates_covariance_only():
    rng = np.random.default_rng(7)
    pose = random_pose(rng)
    points = rng.normal(size=(3, 2))
    covs = np.stack([random_spd(rng, 2) for _ in points])
    _, cov = transform_points_with_covariance(pose, None, points, covs)
    rot = rotation(pose.theta())
    np.testing.assert_allclose(cov, rot @ covs @ rot.T, atol=1e-12)
    # a zero pose covariance is the same as None
    _, cov_zero = transform_points_with_covariance(pose, np.zeros((3, 3)), points, covs)
    np.testing.assert_allclose(cov_zero, cov, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_transform_state_positions_by_pose_velocities_by_rotation(seed):
    rng = np.random.default_rng(200 + seed)
    pose = random_pose(rng)
    states = rng.normal(size=(4, 4)) * [5.0, 5.0, 1.0, 1.0]
    out = transform_state(pose, states)
    for s, o in zip(states, out, strict=True):
        np.testing.assert_allclose(o[:2], pose.transformFrom(s[:2]), atol=1e-12)
        np.testing.assert_allclose(o[2:], pose.rotation().rotate(s[2:]), atol=1e-12)
        # the velocity is the time derivative of the transformed trajectory p(t) = T (p + v t)
        deriv = numerical_jacobian(lambda t, s=s: pose.transformFrom(s[:2] + s[2:] * t[0]), np.zeros(1))
        np.testing.assert_allclose(o[2:], deriv[:, 0], atol=JAC_TOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_right_to_left_covariance_is_adjoint_conjugation(seed):
    rng = np.random.default_rng(300 + seed)
    pose = random_pose(rng)
    sigma = random_spd(rng, 3, 0.2)
    left = right_to_left_covariance(pose, sigma)
    ad = pose.AdjointMap()
    np.testing.assert_allclose(left, ad @ sigma @ ad.T, rtol=1e-12, atol=1e-12)
    # numerically: T Exp(xi) = Exp(eta) T with eta = Log(T Exp(xi) T^-1) = Ad_T xi
    numeric = numerical_jacobian(
        lambda xi: gtsam.Pose2.Logmap(pose.compose(exp(xi)).compose(pose.inverse())), np.zeros(3)
    )
    np.testing.assert_allclose(numeric, ad, atol=JAC_TOL)
    np.testing.assert_allclose(left, numeric @ sigma @ numeric.T, rtol=1e-6, atol=1e-9)
    assert_spd(left)
    np.testing.assert_allclose(left_to_right_covariance(pose, left), sigma, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_compose_covariance_matches_gtsam_and_numerical(seed):
    rng = np.random.default_rng(400 + seed)
    a, b = random_pose(rng), random_pose(rng)
    sigma_a, sigma_b = random_spd(rng, 3, 0.1), random_spd(rng, 3, 0.1)
    c, sigma_c = compose_covariance(a, sigma_a, b, sigma_b)
    assert c.equals(a.compose(b), 1e-12)
    h1 = np.zeros((3, 3), order="F")
    h2 = np.zeros((3, 3), order="F")
    a.compose(b, h1, h2)
    np.testing.assert_allclose(sigma_c, h1 @ sigma_a @ h1.T + h2 @ sigma_b @ h2.T, rtol=1e-10, atol=1e-12)

    # numerically: xi_c = Log(c^-1 (a Exp(xi_a)) (b Exp(xi_b)))
    def xi_c(v):
        return gtsam.Pose2.Logmap(c.between(a.compose(exp(v[:3])).compose(b.compose(exp(v[3:])))))

    jac = numerical_jacobian(xi_c, np.zeros(6))
    np.testing.assert_allclose(jac[:, :3], h1, atol=JAC_TOL)
    np.testing.assert_allclose(jac[:, 3:], np.eye(3), atol=JAC_TOL)
    joint = np.zeros((6, 6))
    joint[:3, :3], joint[3:, 3:] = sigma_a, sigma_b
    np.testing.assert_allclose(sigma_c, jac @ joint @ jac.T, rtol=1e-6, atol=1e-9)
    assert_spd(sigma_c)


@pytest.mark.parametrize("seed", SEEDS)
def test_landmark_drift_jacobian_matches_gtsam_and_numerical(seed):
    rng = np.random.default_rng(500 + seed)
    points = rng.uniform(-10.0, 10.0, size=(5, 2))
    jac = landmark_drift_jacobian(points)
    for p, j in zip(points, jac, strict=True):
        # p_L(delta) = inv(Exp(delta)) p_L at W_T_L = I: gtsam's transformTo Jacobian w.r.t. the pose
        h1 = np.zeros((2, 3), order="F")
        gtsam.Pose2().transformTo(p, h1)
        np.testing.assert_allclose(j, h1, atol=1e-12)
        # and for any placement W_T_L: the landmark is fixed in the world, the frame moves by Exp(delta)
        w_t_l = random_pose(rng)
        p_w = w_t_l.transformFrom(p)
        numeric = numerical_jacobian(lambda d, p_w=p_w, w=w_t_l: w.compose(exp(d)).transformTo(p_w), np.zeros(3))
        np.testing.assert_allclose(j, numeric, atol=JAC_TOL)


def random_odometry_step(rng, pose, sigma):
    """One odometry increment D with noise e: T1 = T0 D, Sigma1 = Ad(D^-1) Sigma0 Ad(D^-1)^T + Sigma_e."""
    step = gtsam.Pose2(*rng.normal(size=3) * [1.0, 0.3, 0.4])
    sigma_e = random_spd(rng, 3, 0.05)
    pose1, sigma1 = compose_covariance(pose, sigma, step, sigma_e)
    return step, sigma_e, pose1, sigma1


@pytest.mark.parametrize("seed", SEEDS)
def test_local_frame_drift_is_the_growth_of_the_placement_covariance(seed):
    """W_T_L = W_T_B * inv(T_L_B): with T_true = T_est Exp(xi), W_T_L = W_T_L0 Exp(Ad(T_est) xi) and one
    odometry step with noise e moves it by Exp(Ad(T_1) e), so Q = Ad(T_1) Sigma_e Ad(T_1)^T."""
    rng = np.random.default_rng(600 + seed)
    pose0 = random_pose(rng)
    sigma0 = random_spd(rng, 3, 0.1)
    step, sigma_e, pose1, sigma1 = random_odometry_step(rng, pose0, sigma0)
    q = local_frame_drift(pose0, sigma0, pose1, sigma1)
    ad1 = pose1.AdjointMap()
    np.testing.assert_allclose(q, ad1 @ sigma_e @ ad1.T, rtol=1e-8, atol=1e-10)
    assert_spd(q)

    # numerically: placement change Log(W_T_L(0)^-1 W_T_L(1)) as a function of (xi_0, e), W_T_L0 = I
    def change(v):
        xi0, e = v[:3], v[3:]
        body0 = pose0.compose(exp(xi0))  # true T_L0_B(0)
        body1 = body0.compose(step).compose(exp(e))  # true T_L0_B(1)
        placement0 = body0.compose(pose0.inverse())
        placement1 = body1.compose(pose1.inverse())
        return gtsam.Pose2.Logmap(placement0.between(placement1))

    jac = numerical_jacobian(change, np.zeros(6))
    np.testing.assert_allclose(jac[:, :3], 0.0, atol=JAC_TOL)  # the earlier error does not move it
    np.testing.assert_allclose(jac[:, 3:], ad1, atol=JAC_TOL)
    joint = np.zeros((6, 6))
    joint[:3, :3], joint[3:, 3:] = sigma0, sigma_e
    np.testing.assert_allclose(q, jac @ joint @ jac.T, rtol=1e-6, atol=1e-9)


def test_local_frame_drift_projects_a_shrinking_covariance_to_psd():
    rng = np.random.default_rng(11)
    pose = random_pose(rng)
    sigma = random_spd(rng, 3, 0.1)
    q = local_frame_drift(pose, sigma, pose, 0.5 * sigma)  # covariance shrank: the difference is negative
    assert_spd(q)
    np.testing.assert_allclose(q, 0.0, atol=1e-12)


def test_first_order_covariance_of_a_transformed_point_matches_monte_carlo():
    """For small noise, the sample covariance of (T Exp(xi)) (p + n) matches F Sigma F^T + R P R^T."""
    rng = np.random.default_rng(12345)
    samples = 40_000
    for _ in range(3):
        pose = random_pose(rng)
        sigma_pose = random_spd(rng, 3, 0.02)
        point = rng.uniform(-8.0, 8.0, size=2)
        point_cov = random_spd(rng, 2, 0.05)
        _, cov = transform_points_with_covariance(pose, sigma_pose, point[None], point_cov[None])
        xi = rng.multivariate_normal(np.zeros(3), sigma_pose, size=samples)
        noise = rng.multivariate_normal(np.zeros(2), point_cov, size=samples)
        q = np.array([pose.compose(exp(x)).transformFrom(point + n) for x, n in zip(xi, noise, strict=True)])
        sample = np.cov(q.T)
        # sampling error of a covariance from 40k draws is ~sqrt(2/40k) = 0.7 %; the first-order error is
        # of the order of the squared noise (a few 1e-3 here)
        error = np.linalg.norm(sample - cov[0]) / np.linalg.norm(cov[0])
        assert error < 0.02, error
        # the mean stays at T p up to the second-order bias (about sigma_theta^2 |p| / 2) and sampling error
        bias = sigma_pose[2, 2] * np.linalg.norm(point) + 5 * np.sqrt(np.trace(cov[0]) / samples)
        np.testing.assert_allclose(q.mean(axis=0), pose.transformFrom(point), atol=bias)


def test_covariance_sqrt_squares_back_also_when_singular():
    rng = np.random.default_rng(8)
    a = rng.normal(size=(3, 3))
    for sigma in (a @ a.T + 0.01 * np.eye(3), np.outer(a[0], a[0]), np.zeros((3, 3))):
        root = covariance_sqrt(sigma)
        np.testing.assert_array_equal(root, root.T)
        np.testing.assert_allclose(root @ root.T, sigma, atol=1e-12)
        assert np.linalg.eigvalsh(root).min() >= -1e-12
