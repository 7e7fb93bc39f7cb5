"""The frame-aligner interface shared by every alignment method.

Robot i runs one aligner per neighbour j. An aligner estimates ``T_i^j`` (maps points from i's local frame
into j's) and its right-perturbation covariance ``Sigma_i^j``. The robot node feeds it, every frame, its
own odometry and the co-visible dynamic correspondences of the KCF exchange, and, whenever maps are shared,
both robots' landmark maps. The tracker uses :meth:`Aligner.estimate` for its tail-to-tail transforms.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import gtsam
import numpy as np

from ..io.messages import Odometry, Pose
from ..messages import LandmarkEntry, MapShare
from ..tracking.tracker import DynamicCorrespondence

__all__ = ["Aligner", "AlignmentEstimate"]


@dataclass(frozen=True)
class AlignmentEstimate:
    """``T_i^j`` at ``stamp``, its covariance (None: treated as exact), and the association gate scale.

    ``tracker_covariance`` is what the tracker's tail-to-tail transform uses (None for methods that do not
    feed their uncertainty back, such as ``graph-nocov``); ``covariance`` is what gets reported.

    ``coupling_sigma`` [m], when set, lets the tracker share a track with the neighbour only where the
    alignment's uncertainty projected at the track (one standard deviation) is below it, and ``coupled``
    False shares none: information the neighbour could not associate reliably would only make ghosts.
    ``provisional`` True lets robot i still *report* the neighbour's tracks that its fusion leaves out,
    unfused, where none of its own explain them (:meth:`KCFTracker.provisional_tracks`): nothing contradicts
    the estimate yet.
    ``alignment_error`` says how the tracker treats the error of the estimate: "white" (the paper's eqs. 2-3)
    or "bias" (one error shared over time; see ``GraphConfig.alignment_error``).
    """

    stamp: float
    transform: gtsam.Pose2
    covariance: np.ndarray | None = field(repr=False)
    tracker_covariance: np.ndarray | None = field(default=None, repr=False)
    gate_scale: float = 1.0
    coupled: bool = True
    coupling_sigma: float | None = None
    provisional: bool = False
    alignment_error: Literal["white", "bias"] = "white"


class Aligner(ABC):
    """Estimates T_i^j for one ordered pair (robot, neighbor)."""

    def __init__(self, robot: str, neighbor: str):
        self.robot = robot
        self.neighbor = neighbor
        self._updated = True

    @abstractmethod
    def estimate(self, stamp: float) -> AlignmentEstimate:
        """The current estimate, propagated to ``stamp``."""

    def on_frame(  # noqa: B027 - optional hook
        self, stamp: float, odometry: Odometry, correspondences: Sequence[DynamicCorrespondence]
    ) -> None:
        """Called once per frame after the KCF exchange (default: nothing)."""

    def on_maps(self, stamp: float, own: Sequence[LandmarkEntry], share: MapShare) -> None:  # noqa: B027
        """Called when the neighbour's map share arrives, with this robot's map at the same stamp."""

    def on_detections(  # noqa: B027 - optional hook
        self,
        stamp: float,
        own: np.ndarray,
        neighbor: np.ndarray,
        *,
        own_noise: np.ndarray | None = None,
        neighbor_noise: np.ndarray | None = None,
        own_pose: Pose | None = None,
        neighbor_pose: Pose | None = None,
        neighbor_fused: np.ndarray | None = None,
    ) -> None:
        """Called once per frame with all of this robot's detections (own local frame, (n, 2)) and the
        neighbour's detections it shared this frame (its local frame, (m, 2)), whatever their tracks, with
        their sensor-noise covariances, and both robots' odometry poses ``T_local_body`` at this frame.
        ``neighbor_fused`` (bool, (m,)) marks the neighbour's detections that this robot's tracker fused into
        one of its tracks this frame."""

    def take_updated(self) -> bool:
        """Whether the estimate changed since the last call (the node then writes an alignment message)."""
        updated, self._updated = self._updated, False
        return updated
