"""SE(2) geometry and first-order covariance propagation.

Conventions (the log spec's):

* A pose ``T_a_b`` is the pose of frame b in frame a and maps points ``p_a = T_a_b * p_b``.
* Pose uncertainty is a right (body) perturbation in GTSAM's tangent order (x, y, theta):
  ``T_true = T_est * Exp(xi)``, ``xi ~ N(0, Sigma)``.
* Points are 2-vectors in metres; covariances are in m^2 (and rad^2 for headings).

Point transforms use gtsam.Pose2 Jacobians. For the point ``q = T * p``:

* ``F = dq/dxi = [R, R [-p_y, p_x]^T]`` (2x3, right perturbation of T),
* ``G = dq/dp = R`` (2x2),

so ``cov(q) ~= F Sigma_T F^T + G Sigma_p G^T``. With T the robot's odometry pose this is the
head-to-tail compounding of the paper's eq. (1); with T = T_i^j and p already in robot i's local frame it is
the tail-to-tail transform of eq. (3). The batched versions compute the same Jacobians in closed form with
numpy for many points at once; tests check them against gtsam and numerical derivatives.
"""

from __future__ import annotations

from collections.abc import Iterable

import gtsam
import numpy as np

__all__ = [
    "adjoint",
    "angle_wrap",
    "compose_covariance",
    "covariance_sqrt",
    "landmark_drift_jacobian",
    "left_to_right_covariance",
    "local_frame_drift",
    "nearest_spd",
    "pose2",
    "pose_jacobians",
    "pose_to_matrix",
    "right_to_left_covariance",
    "rotation",
    "state_rotation",
    "symmetrize",
    "transform_points",
    "transform_points_with_covariance",
    "transform_state",
    "xyt",
]


def pose2(x: float | Iterable[float], y: float | None = None, theta: float | None = None) -> gtsam.Pose2:
    """Build a gtsam.Pose2 from (x, y, theta) or from a 3-sequence."""
    if y is None:
        x, y, theta = (float(v) for v in x)  # type: ignore[union-attr]
    return gtsam.Pose2(float(x), float(y), float(theta))


def xyt(pose: gtsam.Pose2) -> np.ndarray:
    """(x, y, theta) of a gtsam.Pose2 as a float array."""
    return np.array([pose.x(), pose.y(), pose.theta()])


class _Recent:
    """The last few results of a pure function of one key, kept because a frame asks for the same one many
    times (the same T_i^j's rotation and Sigma_i^j's square root for every row and message of a neighbour).
    Results are read-only arrays, so a caller cannot change what another one gets."""

    def __init__(self, size: int = 64):
        self.size = size
        self.results: dict = {}

    def get(self, key, compute):
        result = self.results.get(key)
        if result is None:
            if len(self.results) >= self.size:
                self.results.clear()
            result = compute()
            result.setflags(write=False)
            self.results[key] = result
        return result


_ROTATIONS = _Recent()
_STATE_ROTATIONS = _Recent()
_SQRTS = _Recent()


def rotation(theta: float) -> np.ndarray:
    """2x2 rotation matrix R(theta), read-only."""
    theta = float(theta)

    def compute() -> np.ndarray:
        c, s = np.cos(theta), np.sin(theta)
        return np.array([[c, -s], [s, c]])

    return _ROTATIONS.get(theta.hex(), compute)  # hex: -0.0 and 0.0 are different keys


def state_rotation(theta: float) -> np.ndarray:
    """4x4 ``diag(R(theta), R(theta))``, read-only: rotates a state (x, y, vx, vy), position and velocity."""
    theta = float(theta)

    def compute() -> np.ndarray:
        out = np.zeros((4, 4))
        out[:2, :2] = out[2:, 2:] = rotation(theta)
        return out

    return _STATE_ROTATIONS.get(theta.hex(), compute)


def pose_to_matrix(pose: gtsam.Pose2) -> np.ndarray:
    """3x3 homogeneous matrix of a pose."""
    return pose.matrix()


def angle_wrap(theta: float | np.ndarray) -> float | np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(theta), 2.0 * np.pi)


def adjoint(pose: gtsam.Pose2) -> np.ndarray:
    """Adjoint of a pose: ``T Exp(xi) = Exp(Ad_T xi) T``."""
    return pose.AdjointMap()


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """Return (M + M^T) / 2, along the last two axes."""
    return 0.5 * (matrix + np.swapaxes(matrix, -1, -2))


def nearest_spd(matrix: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Nearest symmetric matrix with eigenvalues >= ``floor`` (clips the spectrum).

    Used where a difference of covariances (e.g. odometry growth over a period) should be PSD but round-off
    or a non-monotone upstream estimate makes it slightly indefinite.
    """
    sym = symmetrize(np.asarray(matrix, dtype=float))
    values, vectors = np.linalg.eigh(sym)
    values = np.maximum(values, floor)
    return symmetrize((vectors * values[..., None, :]) @ np.swapaxes(vectors, -1, -2))


def covariance_sqrt(covariance: np.ndarray) -> np.ndarray:
    """The symmetric square root L of a covariance, ``L L^T = L^2 = Sigma`` (the spectrum clipped at 0).

    Unlike a Cholesky factor it is defined for a singular Sigma and varies smoothly with it. Read-only.
    """
    covariance = np.asarray(covariance, dtype=float)

    def compute() -> np.ndarray:
        values, vectors = np.linalg.eigh(symmetrize(covariance))
        return symmetrize((vectors * np.sqrt(np.maximum(values, 0.0))[..., None, :]) @ np.swapaxes(vectors, -1, -2))

    return _SQRTS.get((covariance.shape, covariance.tobytes()), compute)


def right_to_left_covariance(pose: gtsam.Pose2, covariance: np.ndarray) -> np.ndarray:
    """Express a right (body) perturbation covariance as a left (parent-frame) one: Ad Sigma Ad^T."""
    ad = adjoint(pose)
    return symmetrize(ad @ covariance @ ad.T)


def left_to_right_covariance(pose: gtsam.Pose2, covariance: np.ndarray) -> np.ndarray:
    """Inverse of :func:`right_to_left_covariance`."""
    ad_inv = adjoint(pose.inverse())
    return symmetrize(ad_inv @ covariance @ ad_inv.T)


def compose_covariance(
    a: gtsam.Pose2, sigma_a: np.ndarray, b: gtsam.Pose2, sigma_b: np.ndarray
) -> tuple[gtsam.Pose2, np.ndarray]:
    """Compose independent uncertain poses ``c = a * b`` (right perturbations).

    ``xi_c = Ad(b^-1) xi_a + xi_b``, so ``Sigma_c = Ad(b^-1) Sigma_a Ad(b^-1)^T + Sigma_b``.
    """
    ad = adjoint(b.inverse())
    return a.compose(b), symmetrize(ad @ sigma_a @ ad.T + sigma_b)


def transform_points(pose: gtsam.Pose2, points: np.ndarray) -> np.ndarray:
    """Map an (N, 2) array of points through ``pose``: ``R p + t``."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    rot = rotation(pose.theta())
    return points @ rot.T + np.array([pose.x(), pose.y()])


def transform_points_with_covariance(
    pose: gtsam.Pose2,
    pose_covariance: np.ndarray | None,
    points: np.ndarray,
    point_covariances: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Transform points and their covariances through an uncertain pose.

    Args:
        pose: T, mapping points from the source frame into the target frame.
        pose_covariance: 3x3 right-perturbation covariance of T, or None for an exact T.
        points: (N, 2) points in the source frame [m].
        point_covariances: (N, 2, 2) point covariances in the source frame [m^2].

    Returns:
        ``(q, cov_q)`` with ``q = T p`` (N, 2) and ``cov_q = F Sigma_T F^T + R cov_p R^T`` (N, 2, 2).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    point_covariances = np.asarray(point_covariances, dtype=float).reshape(-1, 2, 2)
    rot = rotation(pose.theta())
    transformed = points @ rot.T + np.array([pose.x(), pose.y()])
    covariances = rot @ point_covariances @ rot.T
    if pose_covariance is not None:
        jacobians = pose_jacobians(rot, points)
        covariances = covariances + jacobians @ pose_covariance @ jacobians.swapaxes(1, 2)
    return transformed, symmetrize(covariances)


def pose_jacobians(rot: np.ndarray, points: np.ndarray) -> np.ndarray:
    """d(T p)/d(xi) for a right perturbation of T, for each of (N, 2) points: (N, 2, 3)."""
    n = points.shape[0]
    jac = np.empty((n, 2, 3))
    jac[:, :, :2] = rot
    perp = np.stack([-points[:, 1], points[:, 0]], axis=1)
    jac[:, :, 2] = perp @ rot.T
    return jac


def transform_state(pose: gtsam.Pose2, states: np.ndarray) -> np.ndarray:
    """Map (N, 4) constant-velocity states (x, y, vx, vy) through ``pose``: position by T, velocity by R."""
    states = np.asarray(states, dtype=float).reshape(-1, 4)
    rot = rotation(pose.theta())
    out = np.empty_like(states)
    out[:, :2] = states[:, :2] @ rot.T + np.array([pose.x(), pose.y()])
    out[:, 2:] = states[:, 2:] @ rot.T
    return out


def local_frame_drift(
    previous_pose: gtsam.Pose2,
    previous_covariance: np.ndarray,
    pose: gtsam.Pose2,
    covariance: np.ndarray,
) -> np.ndarray:
    """How much robot i's local frame drifted against the world between two odometry readings.

    With odometry ``T_local_body`` and its right-perturbation covariance Sigma, the true placement of the
    local frame ``W_T_L = T_world_body * inv(T_local_body)`` moves by a right perturbation whose covariance
    is the growth of the odometry covariance expressed in the local frame:

        Q = Ad(T_1) Sigma_1 Ad(T_1)^T - Ad(T_0) Sigma_0 Ad(T_0)^T.

    (A body-frame odometry error e between the readings, ``D_true = D_est Exp(e)``, gives
    ``W_T_L(1) = W_T_L(0) Exp(Ad(T_1) e)`` to first order.)
    The result is projected onto the PSD cone, since upstream covariances need not grow monotonically.
    """
    grown = right_to_left_covariance(pose, covariance) - right_to_left_covariance(previous_pose, previous_covariance)
    return nearest_spd(grown)


def landmark_drift_jacobian(points: np.ndarray) -> np.ndarray:
    """d(p_L)/d(delta) for fixed world points when W_T_L moves by a right perturbation delta: (N, 2, 3).

    ``p_L = inv(W_T_L Exp(delta)) p_W = Exp(-delta) p_L``, so the Jacobian is ``-[I, [-p_y, p_x]^T]``.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    jac = np.zeros((len(points), 2, 3))
    jac[:, 0, 0] = jac[:, 1, 1] = -1.0
    jac[:, 0, 2] = points[:, 1]
    jac[:, 1, 2] = -points[:, 0]
    return jac
