"""``graph``: a windowed GTSAM smoother over the time-varying frame alignment T_i^j(t).

Robot i runs one :class:`GraphAligner` per neighbour j. It estimates the states ``X_k = T_i^j(t_k)``
(``t_k = t_0 + k * period``; X maps points from i's local frame into j's; metres, seconds, radians) and their
right-perturbation covariance Sigma_i^j, composed of three parts, each with its own config section of
``alignment.graph``:

* :mod:`.smoother` (``smoother``): the fixed-lag smoother: a prior on X_0, a random walk between states from
  both robots' odometry drift, and point factors ``X_k p_i = p_j`` that pass a chi-square test;
* :mod:`.correspondences` (``correspondences``): where the point pairs come from: landmarks matched between
  the map shares by ICP, the tracker's co-visible dynamic objects, registered concurrent detections, and the
  robots' sightings of each other;
* :mod:`.trust` (``trust``): whether the estimate may be relied on (validation), the relocalisation checks
  that restart the smoother at a far better supported alignment, and what the tracker may do meanwhile.

Each frame: the map shares (static pairs), then the concurrent detections (sightings, registration, the
relocalisation window), then the odometry and the tracker's pairs; once per period, the check, the period's
co-visible pairs and the smoother update. After it, Sigma_i^j is the marginal covariance of the newest state;
between updates the estimate is held and its covariance grows with the random walk.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import gtsam
import numpy as np

from ..config import GraphConfig
from ..io.messages import Odometry
from ..transport.messages import LandmarkEntry, MapShare
from ..types import AlignerInput, DynamicCorrespondence
from .base import Aligner, AlignmentEstimate
from .correspondences import LandmarkPairs, RegisteredPairs, SightingPairs, TrackerPairs
from .smoother import AlignmentSmoother
from .trust import AlignmentTrust, PriorEvidence

__all__ = ["GraphAligner", "GraphStatistics"]


@dataclass
class GraphStatistics:
    """Counts of what the smoother did (for diagnostics and tests)."""

    states: int = 0
    relocalizations: int = 0
    restarts: int = 0
    """Smoother restarts from the last estimate after an update failed (ill-conditioned window)."""
    lapses: int = 0
    """Validations that lapsed as the estimate's uncertainty grew (:meth:`.trust.AlignmentTrust.is_validated`)."""
    team_restarts: int = 0
    """Smoother restarts at the team's estimate (:mod:`.team`)."""
    gap_restarts: int = 0
    """Smoother restarts after a gap in the log longer than the lag."""
    dynamic_factors: int = 0
    static_factors: int = 0
    sighting_factors: int = 0
    registered_factors: int = 0
    rejected: int = 0
    too_old: int = 0
    unvalidated: int = 0
    """Tracker-associated correspondences left out while the estimate was not yet validated."""
    updates: int = 0
    update_seconds: float = 0.0
    """Time in the periodic smoother updates (new state, factors, relocalisation check, iSAM2, marginal)."""
    work_seconds: float = 0.0
    """All time spent in the aligner (also building factors from every frame's correspondences and maps)."""


class GraphAligner(Aligner):
    """T_i^j of the pair (robot, neighbor): the smoother, the correspondence sources and the trust state."""

    def __init__(
        self,
        robot: str,
        neighbor: str,
        initial: gtsam.Pose2 | None,
        config: GraphConfig | None = None,
        *,
        object_class: str | None = None,
        prior_evidence: PriorEvidence | None = None,
    ):
        """``object_class`` is the scenario's tracked class: ``use_sightings: auto`` uses the robots' sightings of
        each other exactly when that class is ``robot``. ``prior_evidence`` is shared by the graph aligners of
        one robot (:class:`~.trust.PriorEvidence`)."""
        super().__init__(robot, neighbor)
        self.config = cfg = config or GraphConfig()
        sources = cfg.correspondences
        self.stats = GraphStatistics()
        self.smoother = AlignmentSmoother(cfg.smoother, initial, self.stats, f"{robot}->{neighbor}")
        self.landmarks = LandmarkPairs(sources, self.smoother)
        self.tracked = TrackerPairs(sources)
        self.registered = RegisteredPairs(self.smoother)
        self.sightings = SightingPairs(self.smoother, sources.sighting_confidence)
        known = initial is not None
        self.trust = AlignmentTrust(
            cfg.trust, self.smoother, self.landmarks, self.stats, prior_known=known, evidence=prior_evidence
        )
        use = sources.use_sightings
        self.use_sightings = use == "on" or (use == "auto" and object_class == "robot")

    @property
    def uses_team(self) -> bool:
        """Whether :meth:`update` wants :attr:`AlignerInput.team` (the robots track each other)."""
        return self.use_sightings

    @property
    def transform(self) -> gtsam.Pose2:
        """The newest estimate of T_i^j."""
        return self.smoother.transform

    @property
    def covariance(self) -> np.ndarray:
        """Sigma_i^j of the newest state."""
        return self.smoother.covariance

    def estimate(self, stamp: float) -> AlignmentEstimate:
        """The estimate at ``stamp``. Sigma_i^j grows with the drift rate since the newest state.

        Until the estimate is trusted (validated, or uncontested after a relocalisation check, and no
        relocalisation candidate waiting), the tracker does not use it, and the *reported* covariance adds
        the unknown-prior covariance (``smoother.unknown_prior_sigma_*``): the prior's stated sigma says nothing
        about how wrong ``initial_alignment`` may be, and the method does not rely on it either. The tracker's
        covariance stays the smoother's.
        """
        covariance = self.smoother.covariance_at(stamp)
        trusted = self.trust.trusted()
        reported = covariance if trusted else covariance + self.smoother.unknown_prior_covariance
        if not self.config.feed_covariance:  # graph-nocov: the estimate alone, as if it were exact
            return AlignmentEstimate(stamp, self.transform, reported, None)
        return AlignmentEstimate(
            stamp,
            self.transform,
            reported,
            covariance,
            coupled=trusted,
            provisional=self.trust.provisional(),
            smoothed=True,
            covariance_rate=self.smoother.drift_rate(),
        )

    def adopt(self, transform: gtsam.Pose2, covariance: np.ndarray, stamp: float) -> bool:
        """Restart the smoother's window at its newest state from the team's estimate (:mod:`.team`): the
        team's routes agree with one another and not with this pair's estimate. Refused (False) unless this
        pair's association-free evidence (concurrent detections, landmark maps) favours the team's estimate:
        the routes' errors can share a cause (one robot's data feeds all its pairs)."""
        with self._timing():
            if not self.smoother.started or not self.trust.permits(transform):
                return False
            self.smoother.adopt(transform, covariance)
            self.trust.adopted()
            self.stats.team_restarts += 1
            self._updated = True
            return True

    # ------------------------------------------------------------------------------------------ inputs

    @contextmanager
    def _timing(self):
        tic = time.perf_counter()
        try:
            yield
        finally:
            self.stats.work_seconds += time.perf_counter() - tic

    def update(self, frame: AlignerInput) -> None:
        """One frame: the map shares first (static factors), then the concurrent detections (registration,
        relocalisation), then the frame's odometry and co-visible pairs (state advance, dynamic factors)."""
        if frame.neighbor_map is not None:
            self._on_maps(frame.stamp, frame.own_map, frame.neighbor_map)
        if frame.neighbor is not None:
            self._on_detections(frame)
        self._on_frame(frame.stamp, frame.odometry, frame.correspondences)

    def _on_maps(self, stamp: float, own: Sequence[LandmarkEntry], share: MapShare) -> None:
        with self._timing():
            self.smoother.observe_neighbor(stamp, share.odometry.to_gtsam(), share.odometry_covariance)
            if not self.config.correspondences.use_static or not self.smoother.started:
                return
            pairs = self.landmarks.update(stamp, own, share.landmarks)
            if pairs is not None and self.trust.located:  # both maps hold two landmarks or more
                self.trust.validate_with_maps()
                for pair in pairs:
                    self.stats.static_factors += self.smoother.add(pair)

    def _on_detections(self, frame: AlignerInput) -> None:
        stamp, own, neighbor, fused = frame.stamp, frame.own, frame.neighbor, frame.neighbor_fused
        with self._timing():
            if fused is not None and np.shape(fused) != (len(neighbor.points),):
                raise ValueError(
                    f"{self.robot}->{self.neighbor} at {stamp}: neighbor_fused has shape "
                    f"{np.shape(fused)}, expected ({len(neighbor.points)},) like the neighbour's detections"
                )
            if self.use_sightings and own.pose is not None and neighbor.pose is not None:
                self.sightings.observe(
                    stamp, own.points, own.noise, neighbor.points, neighbor.noise, own.pose, neighbor.pose, frame.team
                )
            if not len(own.points) or not len(neighbor.points):
                return
            # copies: both buffers outlive the caller's arrays
            own_points, neighbor_points = np.array(own.points), np.array(neighbor.points)
            if self.config.correspondences.use_dynamic and own.noise is not None and neighbor.noise is not None:
                # registration pairs only the neighbour's detections whose object the tracker left open
                self.registered.append(stamp, own_points, own.noise, neighbor_points, neighbor.noise, fused)
            self.trust.observe(stamp, own_points, neighbor_points)

    def _on_frame(self, stamp: float, odometry: Odometry, correspondences: Sequence[DynamicCorrespondence]) -> None:
        with self._timing():
            pose = odometry.pose.to_gtsam()
            if not self.smoother.started:
                self.smoother.start(stamp, pose, odometry.covariance)
            if self.config.correspondences.use_dynamic and correspondences:
                self.tracked.extend(correspondences)
            self.smoother.bridge_gap(stamp)
            while self.smoother.due(stamp):
                self._advance(stamp, pose, odometry.covariance)

    def _advance(self, stamp: float, pose: gtsam.Pose2, covariance: np.ndarray) -> None:
        """One period: the next state, the relocalisation check, this period's co-visible pairs against the
        (new) estimate, then the smoother update."""
        tic = time.perf_counter()
        k, t_k = self.smoother.begin_period(stamp, pose, covariance)
        self.trust.check(k, t_k)
        tracked, frames = self.tracked.take(), self.registered.take()
        if tracked or frames:
            if frames and self.trust.may_register():
                self.stats.registered_factors += self.smoother.add(self.registered.pairs(frames, tracked))
            if self.trust.is_validated():
                self.stats.dynamic_factors += self.smoother.add(self.tracked.pairs(tracked))
            else:  # made under a loose prior, an association can be wrong and would pull the estimate along
                self.stats.unvalidated += len(tracked)
        sightings = self.sightings.take()
        if len(sightings.stamps) and self.trust.is_validated():
            self.stats.sighting_factors += self.smoother.add(sightings)
        self.smoother.end_period(k, t_k)
        self.stats.updates += 1
        self.stats.update_seconds += time.perf_counter() - tic
        self._updated = True
