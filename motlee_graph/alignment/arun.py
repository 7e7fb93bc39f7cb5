"""``arun``: the paper's frame realignment (Sec. IV), the baseline to beat.

Every realignment period (1 s; maps are shared at 1 Hz):

* Choose the correspondences by the paper's rule: if the number eta of recent concurrent detections of the
  same tracks by both robots reaches tau_eta, use those dynamic pairs; otherwise use the static landmark maps.
* **Static:** ICP between robot i's map (mapped into j's frame with the current estimate) and j's map,
  seeded with the previous estimate, keeping mutual correspondences; weights ``W = 1 / (l_i l_j)`` with l
  the frames since each landmark was last seen.
* **Dynamic:** pairs ``(z_i, z_j)`` of concurrent detections of one track; weights
  ``W = 1 / (|H x_i - z_i| |H x_i - z~_j|)`` with ``x_i`` robot i's estimate of the track and ``z~_j`` j's
  detection brought into i's frame. (The paper writes the inverse of the dot product of the two residuals,
  which can be negative; the authors' code uses the product of their lengths, as here, plus 1e-6.)
* Weighted Arun's method on the pairs, already mapped with the previous estimate, gives the correction
  ``T_realign``, and ``T^(k) = T_realign * T^(k-1)``.
* Sigma_i^j is the paper's heuristic: diagonal, with standard deviations that grow linearly with the
  change between the current and previous estimate, ``sigma = scale * |delta| + floor`` per axis.
* Reactive gate: the association gates are widened by ``s = max(1, rate * |T_realign| / unity)`` with
  ``|T| = |t| + |theta_deg| / degrees_per_metre`` (authors' defaults: rate 2.5, unity 1 m, 8.1712 deg/m).
  The paper's tau_gate is a distance, so the squared-distance gates are multiplied by ``s^2``.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence

import gtsam
import numpy as np

from ..config import ArunConfig
from ..geometry import transform_points
from ..transport.messages import LandmarkEntry, MapShare
from ..types import AlignerInput
from .base import Aligner, AlignmentEstimate
from .registration import icp_mutual_correspondences, weighted_arun

__all__ = ["ArunAligner", "realignment_magnitude"]

logger = logging.getLogger(__name__)


def realignment_magnitude(correction: gtsam.Pose2, degrees_per_metre: float) -> float:
    """The authors' |T| = |t| + |theta in degrees| / degrees_per_metre [m-equivalent]."""
    return float(np.hypot(correction.x(), correction.y()) + abs(np.degrees(correction.theta())) / degrees_per_metre)


class ArunAligner(Aligner):
    def __init__(self, robot: str, neighbor: str, initial: gtsam.Pose2 | None, config: ArunConfig | None = None):
        super().__init__(robot, neighbor)
        self.config = config or ArunConfig()
        self.transform = initial if initial is not None else gtsam.Pose2()
        cfg = self.config
        self.covariance = np.diag(
            [cfg.covariance_floor_translation**2] * 2 + [np.radians(cfg.covariance_floor_heading_deg) ** 2]
        )
        self.gate_scale = 1.0
        self._pairs: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=cfg.dynamic_window)
        self._maps: tuple[Sequence[LandmarkEntry], MapShare] | None = None
        self._last_realign: float | None = None
        self.realignments = 0
        self.last_source: str | None = None

    def estimate(self, stamp: float) -> AlignmentEstimate:
        return AlignmentEstimate(stamp, self.transform, self.covariance, self.covariance, self._gate())

    def _gate(self) -> float:
        return self.gate_scale**2 if self.config.reactive_gate else 1.0

    def update(self, frame: AlignerInput) -> None:
        """Keep the latest maps and the recent co-visible pairs; realign once a ``period``."""
        stamp = frame.stamp
        if frame.neighbor_map is not None:
            self._maps = (frame.own_map, frame.neighbor_map)
        for c in frame.correspondences:
            self._pairs.append((c.stamp, c.point, c.neighbor_point, c.track_position))
        while self._pairs and self._pairs[0][0] < stamp - self.config.dynamic_max_age:
            self._pairs.popleft()
        if self._last_realign is None:
            self._last_realign = stamp
            return
        if stamp - self._last_realign < self.config.period - 1e-3:
            return
        self._last_realign = stamp
        self._realign()

    def _realign(self) -> None:
        cfg = self.config
        eta = len(self._pairs)
        use_dynamic = cfg.source == "dynamic" or (cfg.source == "auto" and eta >= cfg.tau_eta)
        if use_dynamic:
            pairs = self._dynamic_pairs()
            self.last_source = "dynamic"
        else:
            pairs = self._static_pairs()
            self.last_source = "static"
        if pairs is None:
            correction = gtsam.Pose2()
        else:
            source, target, weights = pairs
            moved = transform_points(self.transform, source)
            correction = weighted_arun(moved, target, weights)
        previous = self.transform
        self.transform = correction.compose(previous)
        self.realignments += pairs is not None
        delta = gtsam.Pose2.Logmap(previous.between(self.transform))
        sigma = np.array(
            [
                cfg.covariance_scale_translation * abs(delta[0]) + cfg.covariance_floor_translation,
                cfg.covariance_scale_translation * abs(delta[1]) + cfg.covariance_floor_translation,
                cfg.covariance_scale_heading * abs(delta[2]) + np.radians(cfg.covariance_floor_heading_deg),
            ]
        )
        self.covariance = np.diag(sigma**2)
        magnitude = realignment_magnitude(correction, cfg.degrees_per_metre)
        self.gate_scale = max(1.0, cfg.gate_growth_rate * magnitude / cfg.gate_unity_tolerance)
        self._updated = True

    def _dynamic_pairs(self):
        if len(self._pairs) < 2:
            return None
        own = np.array([p[1] for p in self._pairs])
        theirs = np.array([p[2] for p in self._pairs])
        tracks = np.array([p[3] for p in self._pairs])
        theirs_in_own = transform_points(self.transform.inverse(), theirs)
        d_own = np.linalg.norm(tracks - own, axis=1)
        d_theirs = np.linalg.norm(tracks - theirs_in_own, axis=1)
        weights = 1.0 / (1e-6 + d_own * d_theirs)
        return own, theirs, weights

    def _static_pairs(self):
        if self._maps is None:
            return None
        own, share = self._maps
        if len(own) < self.config.min_landmark_pairs or len(share.landmarks) < self.config.min_landmark_pairs:
            return None
        source = np.array([lm.position for lm in own])
        target = np.array([lm.position for lm in share.landmarks])
        _, matches = icp_mutual_correspondences(source, target, self.transform, self.config.icp_max_distance)
        if len(matches) < self.config.min_landmark_pairs:
            return None
        i_idx = [i for i, _ in matches]
        j_idx = [j for _, j in matches]
        recency = np.array([own[i].recency * share.landmarks[j].recency for i, j in matches], dtype=float)
        return source[i_idx], target[j_idx], 1.0 / recency
