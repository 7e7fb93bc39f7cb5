"""The types that cross a stage boundary inside a robot: what the tracker hands its aligners every frame
(:class:`AlignerInput`, built of :class:`Sightings` and :class:`DynamicCorrespondence`), and what an aligner
hands back to the tracker (:class:`AlignmentEstimate`).

Frames: robot i's quantities are in i's local (odometry) frame, neighbour j's in j's; ``T_i^j`` maps points
from i's local frame into j's. Units: metres, seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from .io.messages import Odometry, Pose, frozen_array
from .transport.messages import LandmarkEntry, MapShare

__all__ = ["AlignerInput", "AlignmentEstimate", "DynamicCorrespondence", "Sightings", "TeamPositions"]


@dataclass(frozen=True)
class DynamicCorrespondence:
    """Concurrent detections of one track by robot i and neighbour j (a co-visible dynamic object).

    ``point``/``covariance`` are i's measurement in i's local frame; ``neighbor_point``/
    ``neighbor_covariance`` are j's measurement of the same track in j's local frame, so that ideally
    ``neighbor_point = T_i^j(stamp) * point``. The covariances are sensor noise only (``G R G^T``).
    ``track_position`` is i's fused estimate (i's frame).
    """

    neighbor: str
    stamp: float
    track_id: str
    point: np.ndarray
    covariance: np.ndarray = field(repr=False)
    neighbor_point: np.ndarray = field(repr=False)
    neighbor_covariance: np.ndarray = field(repr=False)
    track_position: np.ndarray = field(repr=False)

    def __post_init__(self):
        for name, shape in (
            ("point", (2,)),
            ("covariance", (2, 2)),
            ("neighbor_point", (2,)),
            ("neighbor_covariance", (2, 2)),
            ("track_position", (2,)),
        ):
            object.__setattr__(
                self,
                name,
                frozen_array(
                    getattr(self, name), shape, f"dynamic pair of track {self.track_id} with {self.neighbor}: {name}"
                ),
            )


@dataclass(frozen=True)
class Sightings:
    """One robot's detections of the tracked class at one frame: ``points`` (n, 2) in its local frame, their
    sensor-noise covariances ``noise`` (n, 2, 2) = G R G^T (None when not known), and the robot's odometry
    pose ``T_local_body`` at that frame (None when not known)."""

    points: np.ndarray = field(repr=False)
    noise: np.ndarray | None = field(default=None, repr=False)
    pose: Pose | None = None


@dataclass(frozen=True)
class TeamPositions:
    """Where robot i places the team's other robots at one frame, in i's local frame: ``names`` (n,), their
    ``points`` (n, 2) [m] (each robot's odometry position mapped by i's estimate of T_i^k: ``inv(T_i^k) p_k``)
    and ``covariances`` (n, 2, 2) [m^2] (Sigma_i^k projected: ``J Sigma_i^k J^T``). Robots without an
    odometry pose this frame, or without an estimate, are not in it."""

    names: tuple[str, ...] = ()
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    covariances: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)), repr=False)

    def without(self, name: str) -> TeamPositions:
        """The same positions without robot ``name``'s."""
        if name not in self.names:
            return self
        keep = np.array([other != name for other in self.names])
        names = tuple(other for other in self.names if other != name)
        return TeamPositions(names, self.points[keep], self.covariances[keep])


@dataclass(frozen=True)
class AlignerInput:
    """Everything the aligner of pair (i, j) gets at one frame, after the KCF exchange.

    * ``odometry``: i's odometry at ``stamp``;
    * ``correspondences``: the co-visible dynamic objects of this frame with j (the tracker's associations);
    * ``own``: all of i's detections this frame, whatever their tracks;
    * ``neighbor``: the detections j shared this frame (None when no exchange from j arrived), and
      ``neighbor_fused`` (bool, (m,)) which of them i's tracker fused into one of its tracks;
    * ``own_map`` and ``neighbor_map``: i's landmark map at j's map-share stamp and j's map share, when one
      arrived this frame (both None otherwise);
    * ``team``: where i places the team's robots other than i and j (:class:`TeamPositions`), the other
      candidates for a detection of j where the robots track each other (None when not known).
    """

    stamp: float
    odometry: Odometry
    correspondences: tuple[DynamicCorrespondence, ...] = ()
    own: Sightings | None = None
    neighbor: Sightings | None = None
    neighbor_fused: np.ndarray | None = field(default=None, repr=False)
    own_map: tuple[LandmarkEntry, ...] | None = None
    neighbor_map: MapShare | None = None
    team: TeamPositions | None = None


@dataclass(frozen=True)
class AlignmentEstimate:
    """``T_i^j`` at ``stamp``, its covariance (None: treated as exact), and the association gate scale.

    ``tracker_covariance`` is what the tracker's tail-to-tail transform uses (None for methods that do not
    feed their uncertainty back, such as ``graph-nocov``); ``covariance`` is what gets reported.

    ``coupled`` False lets the tracker share no track with the neighbour: information the neighbour could not
    associate reliably would only make ghosts.
    ``provisional`` True lets robot i still *report* the neighbour's tracks that its fusion leaves out,
    unfused, where none of its own explain them (:meth:`KCFTracker.provisional_tracks`): nothing contradicts
    the estimate yet.
    ``smoothed`` True says what kind of estimate this is, not what to do with it: a smoother's, whose error
    changes slowly over time and whose covariance is a posterior marginal (not a heuristic). The tracker's
    own config decides from it (``TrackerConfig.alignment_error`` and ``coupling_sigma``).
    """

    stamp: float
    transform: gtsam.Pose2
    covariance: np.ndarray | None = field(repr=False)
    tracker_covariance: np.ndarray | None = field(default=None, repr=False)
    gate_scale: float = 1.0
    coupled: bool = True
    provisional: bool = False
    smoothed: bool = False
    covariance_rate: np.ndarray | None = field(default=None, repr=False)
    """For a smoothed estimate: how fast its covariance grows until the next one [per s] (shared with the
    neighbours, :mod:`motlee_graph.alignment.team`)."""
