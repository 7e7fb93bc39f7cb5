"""Measurement transforms of the paper's Sec. III-B.

* Into robot i's local frame, head to tail (eq. 1): ``z~_i = T_i z_i``,
  ``R~_i = F Sigma_i F^T + G R_i G^T`` with T_i the odometry pose ``T_local_body`` and Sigma_i its covariance.
* Into neighbour j's local frame, tail to tail (eqs. 2-3): ``z~_j = T_i^j z~_i``,
  ``R~_j = J R~_i J^T + K Sigma_i^j K^T``. The paper writes the last term as ``Sigma_i^j``; for a 2-D point the
  3x3 alignment covariance enters through ``K = d(T p)/d(xi)``, the same Jacobian as F.
* Track states follow the same rule, with velocities rotated: ``P_j = J4 P J4^T + K4 Sigma_i^j K4^T``.

Jacobians: ``F = K = [R, R [-p_y, p_x]^T]`` and ``G = J = R`` (gtsam.Pose2.transformFrom; see geometry).

Treated as a bias instead (``alignment_error: bias``), the alignment term leaves ``R~_j`` and travels as
``Lambda = K L`` with ``L L^T = Sigma_i^j`` (:func:`bias_loadings`): the error ``K xi = Lambda u`` is the same
``u`` for every measurement of the neighbour, and ``Lambda Lambda^T = K Sigma_i^j K^T``.
"""

from __future__ import annotations

from collections import deque

import gtsam
import numpy as np

from ..geometry import (
    covariance_sqrt,
    nearest_spd,
    pose_jacobians,
    right_to_left_covariance,
    rotation,
    transform_points_with_covariance,
    transform_state,
)
from .association import solve_2x2_inverse

__all__ = [
    "DriftHistory",
    "bias_loadings",
    "information_form",
    "to_local_frame",
    "to_neighbor_frame",
    "transform_tracks",
]


def to_local_frame(
    odometry_pose: gtsam.Pose2,
    odometry_covariance: np.ndarray | None,
    points_body: np.ndarray,
    covariances_body: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame detections -> robot's local frame, head to tail (eq. 1). None skips the pose term."""
    return transform_points_with_covariance(odometry_pose, odometry_covariance, points_body, covariances_body)


def to_neighbor_frame(
    alignment: gtsam.Pose2,
    alignment_covariance: np.ndarray | None,
    points_local: np.ndarray,
    covariances_local: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Local-frame measurements -> neighbour j's local frame with T_i^j, tail to tail (eqs. 2-3)."""
    return transform_points_with_covariance(alignment, alignment_covariance, points_local, covariances_local)


def bias_loadings(alignment: gtsam.Pose2, alignment_covariance: np.ndarray, points_local: np.ndarray) -> np.ndarray:
    """``Lambda = K L`` (N, 2, 3) for (N, 2) local-frame points: ``K = d(T_i^j p)/d(xi)``, ``L L^T = Sigma_i^j``."""
    points = np.asarray(points_local, dtype=float).reshape(-1, 2)
    return pose_jacobians(rotation(alignment.theta()), points) @ covariance_sqrt(alignment_covariance)


def transform_tracks(
    alignment: gtsam.Pose2, alignment_covariance: np.ndarray | None, states: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) states and (N, 4, 4) covariances -> neighbour's frame (positions by T, velocities by R)."""
    rot = rotation(alignment.theta())
    j4 = np.zeros((4, 4))
    j4[:2, :2] = rot
    j4[2:, 2:] = rot
    out_states = transform_state(alignment, states)
    out_cov = j4 @ covariances @ j4.T
    if alignment_covariance is not None and len(states):
        states = np.asarray(states)
        k = np.zeros((len(states), 4, 3))
        k[:, :2] = pose_jacobians(rot, states[:, :2])
        k[:, 2:, 2] = pose_jacobians(rot, states[:, 2:])[:, :, 2]  # the heading error rotates the velocity too
        out_cov = out_cov + k @ alignment_covariance @ np.swapaxes(k, 1, 2)
    return out_states, 0.5 * (out_cov + np.swapaxes(out_cov, 1, 2))


def information_form(points: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R^-1 z, R^-1)`` for (N, 2) points and (N, 2, 2) covariances: ``u = H^T R^-1 z``, ``U = H^T R^-1 H``."""
    info = solve_2x2_inverse(covariances)
    return np.einsum("nij,nj->ni", info, points), info


class DriftHistory:
    """How much the local frame drifted over the last ``horizon`` seconds (for "recent" R~_i).

    Keeps the odometry covariance expressed in the local frame, ``Sigma_L = Ad(T) Sigma Ad(T)^T``, and returns
    ``Sigma_L(t) - Sigma_L(t - horizon)``: the right-perturbation covariance of the local frame's placement
    change over the horizon (see :func:`motlee_graph.geometry.local_frame_drift`). A point p in the local
    frame then moves with covariance ``J Q J^T``, ``J = landmark_drift_jacobian(p)``.
    """

    def __init__(self, horizon: float):
        self.horizon = horizon
        self._history: deque[tuple[float, np.ndarray]] = deque()

    def update(self, stamp: float, pose: gtsam.Pose2, covariance: np.ndarray) -> np.ndarray:
        local = right_to_left_covariance(pose, np.asarray(covariance, dtype=float))
        self._history.append((stamp, local))
        while len(self._history) > 1 and self._history[1][0] <= stamp - self.horizon:
            self._history.popleft()
        return nearest_spd(local - self._history[0][1])
