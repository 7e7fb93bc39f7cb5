"""``smoother``: the windowed GTSAM fixed-lag smoother over the alignment states ``X_k = T_i^j(t_k)``.

Frames and units: X_k maps points from robot i's local (odometry) frame into neighbour j's; metres, seconds,
radians; pose covariances are right perturbations in (x, y, theta) order. ``t_k = t_0 + k * period``.

One ``gtsam.IncrementalFixedLagSmoother`` (``lag`` seconds) holds these factors:

* **Prior** on the window's first state: N(``initial_alignment``, ``prior_sigma_*``), or N(identity,
  ``unknown_prior_sigma_*``) without one; after a :meth:`AlignmentSmoother.restart`, the given prior.
* **Random walk** ``BetweenFactorPose2(X_{k-1}, X_k, identity)`` with covariance ``Q dt``. The local frames
  drift against the world as the odometry errs: over dt, ``W_T_Li`` moves by a right perturbation of
  covariance ``Q_i dt``, Q_i the growth rate of i's odometry covariance in its local frame
  (:func:`~motlee_graph.geometry.local_frame_drift`), and likewise j (from its map shares). Since
  ``T_i^j = inv(W_T_Lj) W_T_Li``, ``Q = scale * (Q_i + Ad(X^-1) Q_j Ad(X^-1)^T) + floor``.
* **Correspondences** ``KnownLandmarkFactor2Pose2(X_k, p_i, p_j)``: error ``X_k p_i - p_j``, noise
  ``R Sigma_pi R^T + Sigma_pj`` (R the rotation of X) under a robust loss. Each is attached to the state of
  the period in which it was observed (``attach: observed``), with ``J Q J^T |t_k - t|`` added for the drift
  between its stamp t and t_k (J = d(X p_i)/dX), or to the newest state (``attach: newest``). It is rejected
  unless ``r^T (noise + J Sigma(t) J^T)^-1 r <= chi2.ppf(consistency_probability, 2)``, r its residual at
  the current estimate: the test widens by itself as Sigma_i^j grows.

After each period's update the estimate is the newest state and Sigma_i^j its marginal covariance; between
updates the estimate is held and ``Sigma(t) = Sigma + Q (t - t_k)``. A period without correspondences still
adds a state and its random walk, so the uncertainty keeps growing.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, NamedTuple

import gtsam
import numpy as np
from scipy.stats import chi2

from ..config import SmootherConfig
from ..geometry import adjoint, local_frame_drift, nearest_spd, pose_jacobians, rotation, symmetrize, transform_points
from ..tracking.association import solve_2x2_inverse

if TYPE_CHECKING:
    from .graph import GraphStatistics

__all__ = ["AlignmentSmoother", "PointPairs", "cap_covariance", "pose_sigmas"]

logger = logging.getLogger(__name__)


def _key(k: int) -> int:
    return gtsam.symbol("x", k)


def _new_smoother(lag: float) -> gtsam.IncrementalFixedLagSmoother:
    """An empty fixed-lag smoother over ``lag`` seconds."""
    params = gtsam.ISAM2Params()
    params.findUnusedFactorSlots = True  # otherwise the factor list grows without bound
    return gtsam.IncrementalFixedLagSmoother(lag, params)


def cap_covariance(covariance: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """``covariance`` shrunk where it exceeds ``bound`` (SPD) in the Loewner order: with ``bound = B B^T``,
    the eigenvalues of ``B^-1 C B^-T`` are clipped at 1, so the result is at most ``bound`` in every
    direction and equals ``covariance`` where it is within it."""
    root = np.linalg.cholesky(bound)
    inverse = np.linalg.inv(root)
    values, vectors = np.linalg.eigh(symmetrize(inverse @ covariance @ inverse.T))
    clipped = (vectors * np.minimum(values, 1.0)) @ vectors.T
    return symmetrize(root @ clipped @ root.T)


def pose_sigmas(translation: float, heading_deg: float) -> np.ndarray:
    """Standard deviations (x [m], y [m], theta [rad]) of a Pose2 from a translation and a heading [deg]."""
    return np.array([translation] * 2 + [math.radians(heading_deg)])


class PointPairs(NamedTuple):
    """Correspondences ``X p_i = p_j``: (n,) stamps [s]; (n, 2) points p_i in i's local frame [m] with their
    (n, 2, 2) covariances [m^2]; and the points p_j in j's local frame with theirs."""

    stamps: np.ndarray
    own: np.ndarray
    own_covariance: np.ndarray
    neighbor: np.ndarray
    neighbor_covariance: np.ndarray


class AlignmentSmoother:
    """The states X_k of one pair (i, j), their factors and the newest estimate with its covariance.

    A period runs :meth:`begin_period` (i's drift rate over it), then any :meth:`restart` and :meth:`add`,
    then :meth:`end_period` (the random walk to X_k, the pending factors, the update and the marginal).
    """

    def __init__(self, config: SmootherConfig, initial: gtsam.Pose2 | None, stats: GraphStatistics, name: str):
        self.config = cfg = config
        self.stats = stats
        self.name = name
        """The pair as ``i->j``, for log messages."""
        self.isam = _new_smoother(cfg.lag)
        """The current window's ``gtsam.IncrementalFixedLagSmoother`` (a restart replaces it)."""
        unknown = pose_sigmas(cfg.unknown_prior_sigma_translation, cfg.unknown_prior_sigma_heading_deg)
        self.unknown_prior_covariance = np.diag(unknown**2)
        """Covariance of the prior without an ``initial_alignment`` (x, y, theta)."""
        if initial is not None:
            self.transform = initial
            self._prior_sigmas = pose_sigmas(cfg.prior_sigma_translation, cfg.prior_sigma_heading_deg)
        else:
            self.transform = gtsam.Pose2()
            self._prior_sigmas = unknown
        self.covariance = np.diag(self._prior_sigmas**2)
        """Sigma_i^j of the newest state (right perturbation, x y theta)."""
        self.gate = float(chi2.ppf(cfg.consistency_probability, 2))
        """The consistency test's bound on the squared Mahalanobis distance of a correspondence."""
        self.epoch = 0
        """How many times the smoother restarted: what was derived from the old window is stale."""
        self._t0: float | None = None
        self._k = -1
        self._state_stamp: float | None = None
        self._first = 0  # the window's first state: pending factors of earlier ones are dropped
        self._pending: dict[int, list[gtsam.NonlinearFactor]] = {}
        self._own_at_state: tuple[gtsam.Pose2, np.ndarray] | None = None
        self._own_since: float | None = None  # set across a gap: the stamp of _own_at_state
        self._own_rate = np.zeros((3, 3))
        self._neighbor_share: tuple[float, gtsam.Pose2, np.ndarray] | None = None
        self._neighbor_rate = np.zeros((3, 3))
        self._rates = 0  # bumped whenever a drift rate changes (the cache key of drift_rate)
        self._rate_cache: tuple[tuple, np.ndarray] | None = None
        if cfg.robust_loss == "huber":
            self._kernel = gtsam.noiseModel.mEstimator.Huber.Create(cfg.robust_threshold)
        elif cfg.robust_loss == "cauchy":
            self._kernel = gtsam.noiseModel.mEstimator.Cauchy.Create(cfg.robust_threshold)
        else:
            self._kernel = None

    @property
    def started(self) -> bool:
        """Whether the first state exists (the first odometry arrived)."""
        return self._t0 is not None

    @property
    def t0(self) -> float | None:
        """Stamp [s] of X_0."""
        return self._t0

    def state_time(self, k: int) -> float:
        return self._t0 + k * self.config.period

    def due(self, stamp: float) -> bool:
        """Whether ``stamp`` has reached the next state's time."""
        return stamp >= self.state_time(self._k + 1) - 1e-6

    # ------------------------------------------------------------------------------------------ uncertainty

    def drift_rate(self) -> np.ndarray:
        """Random-walk covariance rate [per second] of X (right perturbation), from both robots' odometry."""
        key = (self.transform.x(), self.transform.y(), self.transform.theta(), self._rates)
        if self._rate_cache is None or self._rate_cache[0] != key:
            cfg = self.config
            ad = adjoint(self.transform.inverse())
            floor = np.diag(
                [cfg.random_walk_floor_translation**2] * 2 + [math.radians(cfg.random_walk_floor_heading_deg) ** 2]
            )
            rate = symmetrize(cfg.random_walk_scale * (self._own_rate + ad @ self._neighbor_rate @ ad.T) + floor)
            self._rate_cache = (key, rate)
        return self._rate_cache[1]

    def covariance_at(self, stamp: float) -> np.ndarray:
        """Sigma_i^j propagated to ``stamp`` with the drift rate since the newest state."""
        if self._state_stamp is None:
            return self.covariance
        return self.covariance + self.drift_rate() * max(0.0, stamp - self._state_stamp)

    def covariances_at(self, stamps: np.ndarray) -> np.ndarray:
        """:meth:`covariance_at` of each of (n,) stamps: (n, 3, 3)."""
        if self._state_stamp is None:
            return np.broadcast_to(self.covariance, (len(stamps), 3, 3))
        gaps = np.maximum(0.0, stamps - self._state_stamp)
        return self.covariance + self.drift_rate() * gaps[:, None, None]

    def observe_neighbor(self, stamp: float, pose: gtsam.Pose2, covariance: np.ndarray) -> None:
        """j's odometry pose and covariance at one of its map shares: j's drift rate since the previous one."""
        if self._neighbor_share is not None:
            previous_stamp, previous_pose, previous_cov = self._neighbor_share
            if stamp > previous_stamp:
                grown = local_frame_drift(previous_pose, previous_cov, pose, covariance)
                self._neighbor_rate = grown / (stamp - previous_stamp)
                self._rates += 1
        self._neighbor_share = (stamp, pose, np.array(covariance))

    # ------------------------------------------------------------------------------------------ factors

    def _noise(self, covariance: np.ndarray) -> gtsam.noiseModel.Base:
        """The factor noise model for a symmetric 2x2 ``covariance`` (robust if configured)."""
        gaussian = gtsam.noiseModel.Gaussian.Covariance(covariance)
        if self._kernel is None:
            return gaussian
        return gtsam.noiseModel.Robust.Create(self._kernel, gaussian)

    def add(self, pairs: PointPairs) -> int:
        """Factors ``X p_i = p_j`` for the correspondences that pass the consistency test, for the next update;
        returns how many. Pairs attached to a state that has left the window count as ``too_old``."""
        cfg = self.config
        stamps, p_i, cov_i, p_j, cov_j = pairs
        n = len(stamps)
        if n == 0:
            return 0
        if cfg.attach == "newest":
            ks = np.full(n, self._k + 1)
        else:
            ks = np.maximum(0, np.floor((stamps - self._t0) / cfg.period + 0.5).astype(int))
        fresh = ks >= max(0, self._k - int(cfg.lag / cfg.period) + 2)
        self.stats.too_old += int(n - fresh.sum())
        rot = rotation(self.transform.theta())
        jac = pose_jacobians(rot, p_i)
        jac_t = np.swapaxes(jac, 1, 2)
        point_cov = rot @ cov_i @ rot.T + cov_j
        if cfg.attach == "observed":
            # the drift between each observation and its state's stamp
            gaps = np.abs(self._t0 + ks * cfg.period - stamps)
            point_cov = point_cov + (jac @ self.drift_rate() @ jac_t) * gaps[:, None, None]
        residual = transform_points(self.transform, p_i) - p_j
        test_cov = point_cov + jac @ self.covariance_at(float(stamps.max())) @ jac_t
        d2 = np.einsum("ni,nij,nj->n", residual, solve_2x2_inverse(test_cov), residual)
        accepted = fresh & (d2 <= self.gate)
        self.stats.rejected += int((fresh & ~accepted).sum())
        point_cov = symmetrize(point_cov)
        for index in np.flatnonzero(accepted):
            k = int(ks[index])
            factor = gtsam.KnownLandmarkFactor2Pose2(_key(k), p_i[index], p_j[index], self._noise(point_cov[index]))
            self._pending.setdefault(k, []).append(factor)
        return int(accepted.sum())

    # ------------------------------------------------------------------------------------------ states

    def start(self, stamp: float, pose: gtsam.Pose2, covariance: np.ndarray) -> None:
        """X_0 at ``stamp`` with the prior; ``pose`` and ``covariance`` are i's odometry then."""
        self._t0 = stamp
        self._k = 0
        self._insert_first_state(0, stamp, self.transform, gtsam.noiseModel.Diagonal.Sigmas(self._prior_sigmas))
        self._state_stamp = stamp
        self._own_at_state = (pose, np.array(covariance))
        self.stats.states = 1

    def bridge_gap(self, stamp: float) -> bool:
        """Across a gap in the log longer than the lag, restart the window at the last state before ``stamp``
        from the estimate propagated over the gap (capped at the unknown prior: no less known than nothing),
        instead of one update per period of the gap; returns whether it did. Nothing observed in the gap
        could have entered the window anyway."""
        period = self.config.period
        due = math.floor((stamp - self.state_time(self._k)) / period + 1e-6)
        if due * period <= self.config.lag:
            return False
        k = self._k + due - 1
        t_k = self.state_time(k)
        logger.warning(
            "%s: %.1f s without frames; the smoother restarts after the gap", self.name, t_k - self._state_stamp
        )
        propagated = self.covariance + self.drift_rate() * (t_k - self._state_stamp)
        self._own_since = self._state_stamp  # i's drift rate of the next period spans the whole gap
        self.restart(k, t_k, self.transform, cap_covariance(propagated, self.unknown_prior_covariance))
        self._k, self._state_stamp = k, t_k
        self.stats.gap_restarts += 1
        return True

    def begin_period(self, stamp: float, pose: gtsam.Pose2, covariance: np.ndarray) -> tuple[int, float]:
        """The next state's index k and time t_k, with i's drift rate from its odometry at ``stamp``."""
        k = self._k + 1
        previous_pose, previous_cov = self._own_at_state
        grown = local_frame_drift(previous_pose, previous_cov, pose, covariance)
        since, self._own_since = (self._state_stamp if self._own_since is None else self._own_since), None
        self._own_rate = grown / max(stamp - since, 1e-9)
        self._rates += 1
        self._own_at_state = (pose, np.array(covariance))
        return k, self.state_time(k)

    def end_period(self, k: int, t_k: float) -> None:
        """Add X_k with its random-walk factor (unless a restart put it there) and every pending factor up to
        it, update, and take the new estimate and its marginal; on a failed update, restart from the last
        estimate with its propagated covariance."""
        dt = max(t_k - self._state_stamp, 1e-9)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        if k != self._first:
            step = nearest_spd(self.drift_rate() * dt, 1e-12)
            noise = gtsam.noiseModel.Gaussian.Covariance(step)
            graph.add(gtsam.BetweenFactorPose2(_key(k - 1), _key(k), gtsam.Pose2(), noise))
            values.insert(_key(k), self.transform)
            stamps.insert((_key(k), t_k))
        for index in sorted(self._pending):
            if index <= k:
                for factor in self._pending.pop(index):
                    if index >= self._first:
                        graph.add(factor)
        try:
            self.isam.update(graph, values, stamps)
            self.transform = self.isam.calculateEstimatePose2(_key(k))
            self.covariance = nearest_spd(self.isam.marginalCovariance(_key(k)), 1e-12)
        except RuntimeError as error:  # gtsam's IndeterminateLinearSystemException: ill-conditioned window
            logger.warning(
                "%s: smoother update failed at %.1f s (%s); restarting from the last estimate",
                self.name,
                t_k - self._t0,
                str(error).strip().splitlines()[0],
            )
            self.restart(k, t_k, self.transform, self.covariance + self.drift_rate() * dt)
            self.stats.restarts += 1
        self._k = k
        self._state_stamp = t_k
        self.stats.states += 1

    def restart(self, k: int, t_k: float, transform: gtsam.Pose2, covariance: np.ndarray) -> None:
        """A new smoother whose first state X_k has the prior N(transform, covariance); pending factors of
        earlier states are dropped (they were formed against the old estimate)."""
        self.isam = _new_smoother(self.config.lag)
        self._pending.clear()
        self.epoch += 1
        self.transform = transform
        self.covariance = nearest_spd(covariance, 1e-12)
        self._insert_first_state(k, t_k, transform, gtsam.noiseModel.Gaussian.Covariance(self.covariance))
        self._first = k

    def _insert_first_state(self, k: int, t_k: float, transform: gtsam.Pose2, noise: gtsam.noiseModel.Base) -> None:
        """Start the (empty) smoother's window at X_k = ``transform`` with a prior of ``noise`` on it."""
        graph = gtsam.NonlinearFactorGraph()
        graph.add(gtsam.PriorFactorPose2(_key(k), transform, noise))
        values = gtsam.Values()
        values.insert(_key(k), transform)
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((_key(k), t_k))
        self.isam.update(graph, values, stamps)
