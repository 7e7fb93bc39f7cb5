"""``correspondences``: the point pairs ``X p_i = p_j`` that constrain T_i^j, from four sources.

Frames and units: p_i is in robot i's local frame and p_j in neighbour j's [m]; their covariances [m^2] are
sensor noise (``G R G^T``) unless said otherwise; stamps [s]. Every source reads the smoother's current
estimate X (rotation R) and its covariance Sigma(t), and hands :class:`~.smoother.PointPairs` to
:meth:`~.smoother.AlignmentSmoother.add`, which tests and attaches them.

* :class:`LandmarkPairs` (static): landmarks matched between the two maps by ICP, seeded with X, mutual
  correspondences only, within ``clip(3 sigma, icp_max_distance, icp_max_distance_limit)``, sigma the largest
  standard deviation of where X maps the maps' centre c (``sqrt(max eig(J_c Sigma J_c^T))``). The detections
  of a landmark since the previous share are the new information: a pair takes one such observation on each
  side (each used once) within ``max_landmark_gap`` of each other, at the later stamp, and the older side's
  covariance grows by ``J Q J^T gap`` (Q the drift rate).
* :class:`TrackerPairs` (dynamic): the tracker's co-visible pairs of one track, every n-th.
* :class:`RegisteredPairs`: concurrent detections the tracker did not pair: at each stamp, a detection a of
  i and b of j that are each other's only candidate inside the gate
  ``(X a - b)^T (R S_a R^T + J_a Sigma(t) J_a^T + S_b)^-1 (X a - b) <= gate``.
* :class:`SightingPairs`: where the robots track each other, i's detection of j pairs with j's odometry
  position, and j's detection of i with i's (each exact, covariance zero, in its own local frame: T_i^j is
  defined against them), when it is the only detection inside the gate and, among the team's robots that i
  can place (:func:`team_positions`), the one sighted with posterior probability ``sighting_confidence``:
  ``L_j / (L_j + sum_k L_k) >= sighting_confidence``, ``L`` the Gaussian likelihood of the detection at each
  robot's predicted position (its uncertainty included). Another robot near where j should be makes the
  sighting ambiguous; one whose place i does not know spreads its likelihood thin and hardly counts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import gtsam
import numpy as np
from scipy.special import logsumexp

from ..config import CorrespondenceConfig
from ..geometry import pose_jacobians, rotation, transform_points
from ..io.messages import Pose
from ..tracking.association import mahalanobis_squared, solve_2x2_inverse
from ..tracking.scoring import log_likelihoods
from ..transport.messages import LandmarkEntry
from ..types import AlignmentEstimate, DynamicCorrespondence, TeamPositions
from .registration import icp_mutual_correspondences, mutual_pairs
from .smoother import AlignmentSmoother, PointPairs

__all__ = [
    "DetectionFrame",
    "LandmarkPairs",
    "RegisteredPairs",
    "SightingPairs",
    "TrackerPairs",
    "team_positions",
    "untaken_detections",
]


def _stacked(rows: Sequence[tuple]) -> PointPairs:
    """PointPairs of rows (stamp, p_i, cov_i, p_j, cov_j)."""
    if not rows:
        return PointPairs(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)))
    return PointPairs(*(np.array(column) for column in zip(*rows, strict=True)))


def _unambiguous(d2: np.ndarray, gate: float) -> bool:
    """Exactly one candidate inside the gate."""
    return int(np.count_nonzero(d2 <= gate)) == 1


# ---------------------------------------------------------------------------------------------- landmarks


@dataclass
class _Observation:
    point: np.ndarray
    covariance: np.ndarray
    stamp: float


class LandmarkPairs:
    """Static pairs from the map shares: the new observations of the landmarks ICP matches between the maps."""

    def __init__(self, config: CorrespondenceConfig, smoother: AlignmentSmoother):
        self.config = config
        self._smoother = smoother
        self._own: dict[str, _Observation] = {}
        self._neighbor: dict[str, _Observation] = {}
        self._icp_cache: tuple | None = None
        self.maps: tuple[np.ndarray, np.ndarray] | None = None
        """Landmark positions (n, 2) of i's and (m, 2) of j's latest maps that held two or more each."""

    def update(self, stamp: float, own: Sequence[LandmarkEntry], theirs: Sequence[LandmarkEntry]):
        """One map share at ``stamp`` (i's map then, and j's): its pairs, one :class:`PointPairs` each, or None
        when a map holds fewer than two landmarks (then :attr:`maps` stays as it was)."""
        cfg = self.config
        floor = np.eye(2) * cfg.landmark_covariance_floor
        for entries, store in ((own, self._own), (theirs, self._neighbor)):
            for entry in entries:
                if entry.observation is not None:
                    store[entry.id] = _Observation(
                        entry.observation, entry.observation_covariance + floor, entry.observation_stamp
                    )
            for landmark_id in [k for k, o in store.items() if stamp - o.stamp > cfg.max_landmark_gap + 1.0]:
                del store[landmark_id]
        if len(own) < 2 or len(theirs) < 2:
            return None
        source = np.array([e.position for e in own])
        target = np.array([e.position for e in theirs])
        self.maps = (source, target)
        if not self._own or not self._neighbor:
            return []  # nothing new on one side: no pair to form
        pairs = []
        for a, b in self._matches(stamp, own, theirs, source, target):
            mine = self._own.get(own[a].id)
            other = self._neighbor.get(theirs[b].id)
            if mine is None or other is None or abs(mine.stamp - other.stamp) > cfg.max_landmark_gap:
                continue
            pairs.append(self._pair(mine, other))
            del self._own[own[a].id]
            del self._neighbor[theirs[b].id]
        return pairs

    def agreement(self, transform: gtsam.Pose2, distance: float | None = None) -> int:
        """How many landmarks of :attr:`maps` are mutual nearest neighbours within ``distance`` [m] (default
        ``icp_max_distance``) under ``transform``."""
        own, theirs = self.maps
        return len(mutual_pairs(own, theirs, transform, self.config.icp_max_distance if distance is None else distance))

    def _pair(self, mine: _Observation, other: _Observation) -> PointPairs:
        """The pair at the time both had been seen; the older side drifted meanwhile."""
        smoother = self._smoother
        when = max(mine.stamp, other.stamp)
        gap = abs(mine.stamp - other.stamp)
        cov_i, cov_j = mine.covariance, other.covariance
        if gap > 0:
            rot = rotation(smoother.transform.theta())
            jac = pose_jacobians(rot, mine.point[None])[0]
            extra = jac @ smoother.drift_rate() @ jac.T * gap
            if mine.stamp < other.stamp:  # express the inflation in i's frame
                cov_i = cov_i + rot.T @ extra @ rot
            else:
                cov_j = cov_j + extra
        return PointPairs(np.array([when]), mine.point[None], cov_i[None], other.point[None], cov_j[None])

    def _matches(self, stamp, own, theirs, source, target) -> list[tuple[int, int]]:
        """ICP's mutual landmark pairs, reused while both maps hold the same landmarks, the estimate has not
        moved and the smoother has not restarted (ICP is the costly part of a map share)."""
        transform, epoch = self._smoother.transform, self._smoother.epoch
        ids = (tuple(e.id for e in own), tuple(e.id for e in theirs))
        cached = self._icp_cache
        if cached is not None and cached[0] == ids and cached[4] == epoch and stamp - cached[1] < 5.0:
            moved = np.abs(gtsam.Pose2.Logmap(cached[2].between(transform)))
            if moved[0] < 0.05 and moved[1] < 0.05 and moved[2] < math.radians(0.5):
                return cached[3]
        _, matches = icp_mutual_correspondences(source, target, transform, self._icp_distance(stamp, source))
        self._icp_cache = (ids, stamp, transform, matches, epoch)
        return matches

    def _icp_distance(self, stamp: float, points: np.ndarray) -> float:
        """Search radius for map correspondences: 3 sigma of where X maps the maps' centre, within limits."""
        cfg = self.config
        smoother = self._smoother
        rot = rotation(smoother.transform.theta())
        jac = pose_jacobians(rot, points.mean(axis=0)[None])[0]
        sigma = math.sqrt(max(np.linalg.eigvalsh(jac @ smoother.covariance_at(stamp) @ jac.T)))
        return float(np.clip(3.0 * sigma, cfg.icp_max_distance, cfg.icp_max_distance_limit))


# ---------------------------------------------------------------------------------------------- tracker pairs


class TrackerPairs:
    """The tracker's co-visible pairs (:class:`~motlee_graph.types.DynamicCorrespondence`), gathered over a
    period; a track's consecutive pairs are strongly correlated, so only every ``dynamic_decimation``-th
    of a track is used."""

    def __init__(self, config: CorrespondenceConfig):
        self._decimation = config.dynamic_decimation
        self._seen: dict[str, int] = {}
        self._buffer: list[DynamicCorrespondence] = []

    def extend(self, correspondences: Sequence[DynamicCorrespondence]) -> None:
        self._buffer.extend(correspondences)

    def take(self) -> list[DynamicCorrespondence]:
        """The pairs gathered since the last call."""
        taken, self._buffer = self._buffer, []
        return taken

    def pairs(self, correspondences: Sequence[DynamicCorrespondence]) -> PointPairs:
        """The used ones of ``correspondences`` (counting each track's pairs for the decimation)."""
        chosen = []
        for c in correspondences:
            if self._decimation > 1:
                count = self._seen.get(c.track_id, 0)
                self._seen[c.track_id] = count + 1
                if count % self._decimation:
                    continue
            chosen.append(c)
        return _stacked([(c.stamp, c.point, c.covariance, c.neighbor_point, c.neighbor_covariance) for c in chosen])


# ---------------------------------------------------------------------------------------------- registered


class DetectionFrame(NamedTuple):
    """Both robots' detections at one stamp [s]: i's (n, 2) with noise (n, 2, 2), and those of j's (m, 2) with
    noise (m, 2, 2) that i's tracker left open."""

    stamp: float
    own: np.ndarray
    own_noise: np.ndarray
    neighbor: np.ndarray
    neighbor_noise: np.ndarray


def untaken_detections(
    frames: Sequence[DetectionFrame], side: Literal["own", "neighbor"], taken: Sequence[tuple[float, float, float]]
):
    """One robot's detections of ``frames`` that are not among ``taken`` (stamp, x, y): their stamps, points,
    covariances and frame indices, in frame order."""
    counts = [len(getattr(frame, side)) for frame in frames]
    stamps = np.repeat([frame.stamp for frame in frames], counts).astype(float)
    points = np.concatenate([getattr(frame, side) for frame in frames]).reshape(-1, 2)
    covariances = np.concatenate([getattr(frame, f"{side}_noise") for frame in frames]).reshape(-1, 2, 2)
    frame_ids = np.repeat(np.arange(len(frames)), counts)
    if taken:
        keys = np.column_stack([stamps, points])
        free = ~(keys[:, None, :] == np.array(taken, dtype=float)[None]).all(axis=2).any(axis=1)
        return stamps[free], points[free], covariances[free], frame_ids[free]
    return stamps, points, covariances, frame_ids


class RegisteredPairs:
    """Co-visible pairs the tracker did not associate (e.g. because the neighbour's rows were not coupled).

    Detections already in a tracker pair are left out, so no detection counts twice, and so are the
    neighbour's detections that the tracker fused into any of this robot's tracks (``neighbor_fused``): the
    tracker has decided which object each of those is. Without that, where i sees only A and j only B (people
    walking together, or one robot's view occluded), the pair A-B is each other's only candidate once
    Sigma_i^j has grown, and a few seconds of it pull the estimate by the distance between them.
    """

    def __init__(self, smoother: AlignmentSmoother):
        self._smoother = smoother
        self._frames: list[DetectionFrame] = []

    def append(self, stamp, own, own_noise, neighbor, neighbor_noise, neighbor_fused=None) -> None:
        """Keep one frame's detections (the neighbour's that ``neighbor_fused`` (m,) does not mark)."""
        free = ~np.asarray(neighbor_fused, bool) if neighbor_fused is not None else np.ones(len(neighbor), bool)
        if free.any():
            self._frames.append(
                DetectionFrame(stamp, own, np.array(own_noise), neighbor[free], np.array(neighbor_noise)[free])
            )

    def take(self) -> list[DetectionFrame]:
        """The frames kept since the last call."""
        taken, self._frames = self._frames, []
        return taken

    def pairs(self, frames: Sequence[DetectionFrame], associated: Sequence[DynamicCorrespondence]) -> PointPairs:
        """The unambiguous pairs of ``frames`` under the current estimate, but for ``associated``'s points."""
        smoother = self._smoother
        stamps, a, ca, frame_a = untaken_detections(frames, "own", [(c.stamp, *c.point) for c in associated])
        _, b, cb, frame_b = untaken_detections(frames, "neighbor", [(c.stamp, *c.neighbor_point) for c in associated])
        if not len(a) or not len(b):
            return _stacked([])
        rot = rotation(smoother.transform.theta())
        jac = pose_jacobians(rot, a)
        s_a = rot @ ca @ rot.T + jac @ smoother.covariances_at(stamps) @ np.swapaxes(jac, 1, 2)
        rows, cols = np.nonzero(frame_a[:, None] == frame_b[None, :])  # every pair of one stamp
        innovation = transform_points(smoother.transform, a)[rows] - b[cols]
        d2 = np.einsum("ni,nij,nj->n", innovation, solve_2x2_inverse(s_a[rows] + cb[cols]), innovation)
        inside = d2 <= smoother.gate
        rows, cols = rows[inside], cols[inside]
        only = (np.bincount(rows, minlength=len(a))[rows] == 1) & (np.bincount(cols, minlength=len(b))[cols] == 1)
        rows, cols = rows[only], cols[only]
        return PointPairs(stamps[rows], a[rows], ca[rows], b[cols], cb[cols])


# ---------------------------------------------------------------------------------------------- sightings


def team_positions(estimates: dict[str, AlignmentEstimate], poses: dict[str, Pose]) -> TeamPositions:
    """Where robot i places each robot k of ``estimates`` (i's estimates of T_i^k) that has an odometry pose in
    ``poses`` (k's own, in k's local frame): ``q = inv(T_i^k) p_k`` in i's frame, with covariance
    ``[I | q_perp] Sigma_i^k [I | q_perp]^T`` (a right perturbation of T_i^k moves ``inv(T_i^k) p`` by
    ``-(xi_t + xi_theta q_perp)``); the reported covariance, which covers an untrusted estimate's doubt."""
    names = [name for name in estimates if name in poses]
    if not names:
        return TeamPositions()
    points = np.array([estimates[n].transform.transformTo(np.array([poses[n].x, poses[n].y])) for n in names])
    sigmas = np.array([_or_zero(estimates[n].covariance) for n in names])
    return TeamPositions(tuple(names), points, _inverse_mapped_covariances(points, sigmas))


def _or_zero(covariance: np.ndarray | None) -> np.ndarray:
    return np.zeros((3, 3)) if covariance is None else covariance


def _inverse_mapped_covariances(points: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """(n, 2, 2) covariances of (n, 2) points ``q = inv(X) p`` under X's right-perturbation covariance ``sigmas``
    ((3, 3) or (n, 3, 3)): ``[I | q_perp] Sigma [I | q_perp]^T``."""
    jac = pose_jacobians(np.eye(2), points)
    return jac @ sigmas @ jac.swapaxes(1, 2)


def sighted_with_confidence(
    point: np.ndarray, noise: np.ndarray, target: np.ndarray, target_cov: np.ndarray, others: TeamPositions
) -> float:
    """Posterior probability that a detection at ``point`` (noise ``noise``) is of the robot predicted at
    ``target`` (``target_cov``) and not of one of ``others`` (same frame), under equal priors:
    ``1 / (1 + sum_k L_k / L_j)``, from the log-likelihoods (no underflow far from every robot)."""
    if not len(others.names):
        return 1.0
    mine = log_likelihoods((point - target)[None], (noise + target_cov)[None])[0]
    theirs = log_likelihoods(point - others.points, noise + others.covariances)
    return float(1.0 / (1.0 + math.exp(min(logsumexp(theirs) - mine, 700.0))))


class SightingPairs:
    """Where the robots track each other: each robot's detection of the other with the other's own position."""

    def __init__(self, smoother: AlignmentSmoother, confidence: float | None = None):
        self._smoother = smoother
        self.confidence = confidence
        """``sighting_confidence``: the posterior a sighting needs against the team's other robots (None: any)."""
        self._rows: list[tuple] = []

    def observe(
        self,
        stamp: float,
        own,
        own_noise,
        neighbor,
        neighbor_noise,
        own_pose: Pose,
        neighbor_pose: Pose,
        team: TeamPositions | None = None,
    ):
        """One frame's detections of i (own, in i's frame) and j (neighbor, in j's) with their noise, and both
        robots' odometry poses: keep the detection nearest to where the estimate puts the other robot, if it
        is the only one inside the gate and no other robot of ``team`` (i's frame, i and j not in it) may
        have been sighted instead (:func:`sighted_with_confidence`)."""
        smoother = self._smoother
        if not smoother.started:
            return
        gate = smoother.gate
        transform = smoother.transform
        rot = rotation(transform.theta())
        covariance = smoother.covariance_at(stamp)
        zero = np.zeros((2, 2))
        me = np.array([own_pose.x, own_pose.y])
        them = np.array([neighbor_pose.x, neighbor_pose.y])
        check = team is not None and self.confidence is not None
        if len(own) and own_noise is not None:
            jac = pose_jacobians(rot, own)
            s_own = rot @ own_noise @ rot.T + jac @ covariance @ np.swapaxes(jac, 1, 2)
            d2 = mahalanobis_squared(transform_points(transform, own), s_own, them[None], zero[None])[:, 0]
            if _unambiguous(d2, gate):
                best = int(np.argmin(d2))
                if not check or self._confident(own[best], own_noise[best], _placed(transform, them, covariance), team):
                    self._rows.append((stamp, own[best], own_noise[best], them, zero))
        if len(neighbor) and neighbor_noise is not None:
            jac = pose_jacobians(rot, me[None])[0]
            me_in_j = transform.transformFrom(me)[None]
            d2 = mahalanobis_squared(neighbor, neighbor_noise, me_in_j, (jac @ covariance @ jac.T)[None])[:, 0]
            if _unambiguous(d2, gate):
                best = int(np.argmin(d2))
                placed = (me_in_j[0], jac @ covariance @ jac.T)
                if not check or self._confident(
                    neighbor[best], neighbor_noise[best], placed, _in_neighbor_frame(team, transform, covariance)
                ):
                    self._rows.append((stamp, me, zero, neighbor[best], neighbor_noise[best]))

    def _confident(self, point, noise, placed: tuple[np.ndarray, np.ndarray], others: TeamPositions) -> bool:
        return sighted_with_confidence(point, noise, *placed, others) >= self.confidence

    def take(self) -> PointPairs:
        """The pairs kept since the last call."""
        taken, self._rows = self._rows, []
        return _stacked(taken)


def _placed(transform: gtsam.Pose2, point: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """j's position ``point`` (j's frame) placed in i's, ``inv(X) p``, with X's covariance projected there."""
    placed = transform.transformTo(point)
    return placed, _inverse_mapped_covariances(placed[None], covariance)[0]


def _in_neighbor_frame(team: TeamPositions, transform: gtsam.Pose2, covariance: np.ndarray) -> TeamPositions:
    """``team`` (i's frame) mapped into j's by X = T_i^j: ``X q`` with covariance ``R C R^T + J Sigma J^T``."""
    rot = rotation(transform.theta())
    jac = pose_jacobians(rot, team.points)
    covs = rot @ team.covariances @ rot.T + jac @ covariance @ jac.swapaxes(1, 2)
    return TeamPositions(team.names, transform_points(transform, team.points), covs)
