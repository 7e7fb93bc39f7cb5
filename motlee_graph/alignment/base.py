"""The frame-aligner interface shared by every alignment method.

Robot i runs one aligner per neighbour j. An aligner estimates ``T_i^j`` (maps points from i's local frame
into j's) and its right-perturbation covariance ``Sigma_i^j``. Every frame, after the KCF exchange, the robot
hands it one :class:`~motlee_graph.types.AlignerInput` (its odometry, the co-visible dynamic correspondences,
both robots' detections and, when maps were shared, both landmark maps) through :meth:`Aligner.update`. The
tracker uses :meth:`Aligner.estimate` for its tail-to-tail transforms.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ..types import AlignerInput, AlignmentEstimate

__all__ = ["Aligner", "AlignmentEstimate"]


class Aligner(ABC):
    """Estimates T_i^j for one ordered pair (robot, neighbor)."""

    uses_team = False
    """Whether :meth:`update` reads :attr:`~motlee_graph.types.AlignerInput.team` (else it is left None)."""

    def __init__(self, robot: str, neighbor: str):
        self.robot = robot
        self.neighbor = neighbor
        self._updated = True

    @abstractmethod
    def estimate(self, stamp: float) -> AlignmentEstimate:
        """The current estimate, propagated to ``stamp``."""

    @abstractmethod
    def update(self, frame: AlignerInput) -> None:
        """Take one frame's evidence about T_i^j (called once per frame, after the KCF exchange)."""

    def adopt(self, transform, covariance, stamp: float) -> bool:
        """Restart from the team's estimate ``transform`` (gtsam.Pose2) with ``covariance`` at ``stamp``
        (:mod:`.team`); returns whether this method can. By default it cannot."""
        return False

    def take_updated(self) -> bool:
        """Whether the estimate changed since the last call (the node then writes an alignment message)."""
        updated, self._updated = self._updated, False
        return updated
