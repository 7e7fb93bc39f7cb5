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

:class:`OwnDetections` is the robot's own front end: one frame's body-frame detections of the tracked class into
:class:`LocalDetections`, with R~_i as ``own_pose_uncertainty`` says.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from ..geometry import (
    covariance_sqrt,
    landmark_drift_jacobian,
    nearest_spd,
    pose_jacobians,
    right_to_left_covariance,
    rotation,
    state_rotation,
    transform_points_with_covariance,
    transform_state,
)
from ..io.messages import Detection
from .association import solve_2x2_inverse

__all__ = [
    "DriftHistory",
    "LocalDetections",
    "OwnDetections",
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
    j4 = state_rotation(alignment.theta())
    out_states = transform_state(alignment, states)
    out_cov = j4 @ covariances @ j4.T
    if alignment_covariance is not None and len(states):
        states = np.asarray(states)
        k = np.zeros((len(states), 4, 3))
        k[:, :2] = pose_jacobians(rot, states[:, :2])
        k[:, 2:, 2] = pose_jacobians(rot, states[:, 2:])[:, :, 2]  # the heading error rotates the velocity too
        out_cov = out_cov + k @ alignment_covariance @ k.swapaxes(1, 2)
    return out_states, 0.5 * (out_cov + out_cov.swapaxes(1, 2))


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


@dataclass(frozen=True, eq=False)
class LocalDetections:
    """One frame's detections of the tracked class in the robot's local frame.

    ``points`` z~_i (M, 2) [m]; ``covariances`` R~_i (M, 2, 2) [m^2], what association and fusion use; ``noise``
    the sensor noise alone, G R_i G^T (M, 2, 2) [m^2], what frame alignment uses (there the robot's drift is
    what is being estimated).
    """

    points: np.ndarray
    covariances: np.ndarray
    noise: np.ndarray

    @classmethod
    def empty(cls) -> LocalDetections:
        covariances = np.zeros((0, 2, 2))
        return cls(np.zeros((0, 2)), covariances, covariances)

    def __len__(self) -> int:
        return len(self.points)


class OwnDetections:
    """Robot i's detections of ``object_class`` into its local frame, head to tail (eq. 1).

    R~_i by ``mode`` (``own_pose_uncertainty``): "full" is the paper's ``F Sigma_i F^T + G R_i G^T`` with the
    whole odometry covariance (it grows without bound); "recent" is ``G R_i G^T + J Q J^T`` with Q the drift of
    the local frame over the last ``horizon`` seconds (:class:`DriftHistory`, the state this owns); "none" is
    ``G R_i G^T``.
    """

    def __init__(self, object_class: str, mode: str, horizon: float):
        self.object_class = object_class
        self.mode = mode
        self.drift = DriftHistory(horizon)

    def __call__(
        self,
        stamp: float,
        odometry_pose: gtsam.Pose2,
        odometry_covariance: np.ndarray,
        detections: Sequence[Detection],
    ) -> LocalDetections:
        drift = self.drift.update(stamp, odometry_pose, odometry_covariance) if self.mode == "recent" else None
        mine = [d for d in detections if d.class_name == self.object_class]
        if not mine:
            return LocalDetections.empty()
        body_points = np.array([d.position for d in mine])
        body_covariances = np.array([d.covariance for d in mine])
        points, noise = to_local_frame(odometry_pose, None, body_points, body_covariances)
        if self.mode == "full":
            _, covariances = to_local_frame(odometry_pose, odometry_covariance, body_points, body_covariances)
        elif self.mode == "recent":
            jac = landmark_drift_jacobian(points)
            covariances = noise + jac @ drift @ jac.swapaxes(1, 2)
        else:
            covariances = noise
        return LocalDetections(points, covariances, noise)
