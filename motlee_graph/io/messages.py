"""Typed, immutable forms of the log spec's messages (``docs/log-format.md``, version 1).

Arrays held by these dataclasses are made read-only on construction, so a message cannot be changed after
it has been validated. Frames and units follow the spec: metres, seconds, radians; poses ``T_a_b`` map
points from frame b into frame a; pose covariances are right perturbations in (x, y, theta) order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import gtsam
import numpy as np

LOG_FORMAT_VERSION = 1

__all__ = [
    "LOG_FORMAT_VERSION",
    "Detection",
    "Detections",
    "FrameAlignment",
    "GroundTruthObject",
    "GroundTruthObjects",
    "GroundTruthPoses",
    "Odometry",
    "Pose",
    "Scenario",
    "Track",
    "Tracks",
    "frozen_array",
]


def frozen_array(values, shape: tuple[int, ...], name: str = "array") -> np.ndarray:
    """A read-only float64 copy of ``values`` reshaped to ``shape``.

    Raises ValueError naming ``name`` (a field, with its message and stamp when the caller knows them) when the
    values are not numbers or do not hold exactly ``prod(shape)`` of them.
    """
    if type(values) is np.ndarray and values.dtype == np.float64 and values.shape == shape:
        # the common case (messages built from stacked arrays): a plain copy, the same values as below
        array = values.copy()
        array.setflags(write=False)
        return array
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: expected numbers of shape {shape}: {error}") from None
    if array.size != math.prod(shape):
        raise ValueError(f"{name}: expected shape {shape}, got shape {array.shape}")
    array = array.reshape(shape)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Pose:
    """An SE(2) pose ``T_a_b`` [m, m, rad]."""

    x: float
    y: float
    theta: float

    def __post_init__(self):
        # Plain floats (not numpy scalars), so that poses compare, hash and serialise the same way.
        for name in ("x", "y", "theta"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def to_gtsam(self) -> gtsam.Pose2:
        return gtsam.Pose2(self.x, self.y, self.theta)

    @classmethod
    def from_gtsam(cls, pose: gtsam.Pose2) -> Pose:
        return cls(float(pose.x()), float(pose.y()), float(pose.theta()))

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


IDENTITY = Pose(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Scenario:
    """The ``/scenario`` header.

    ``links`` is the undirected communication graph (None = all-to-all). ``initial_alignment[r]`` is robot
    r's belief at the start of its local frame's pose ``B_r`` in one shared frame, so that
    ``T_i^j(k0) = inv(B_j) * B_i``.
    """

    name: str
    robots: tuple[str, ...]
    rate_hz: float
    object_class: str
    links: tuple[tuple[str, str], ...] | None = None
    landmark_class: str | None = None
    initial_alignment: Mapping[str, Pose] | None = None
    version: int = LOG_FORMAT_VERSION

    def __post_init__(self):
        object.__setattr__(self, "robots", tuple(self.robots))
        if self.links is not None:
            object.__setattr__(self, "links", tuple((str(a), str(b)) for a, b in self.links))
        if self.initial_alignment is not None:
            object.__setattr__(self, "initial_alignment", MappingProxyType(dict(self.initial_alignment)))

    def neighbors(self, robot: str) -> tuple[str, ...]:
        """One-hop neighbours of ``robot`` in the communication graph, in the order of ``robots``."""
        if self.links is None:
            return tuple(r for r in self.robots if r != robot)
        linked = {b for a, b in self.links if a == robot} | {a for a, b in self.links if b == robot}
        return tuple(r for r in self.robots if r in linked and r != robot)

    def initial_transform(self, robot: str, neighbor: str) -> gtsam.Pose2 | None:
        """``T_i^j(k0) = inv(B_j) * B_i`` from ``initial_alignment``, or None when it is unknown."""
        if self.initial_alignment is None:
            return None
        b_i = self.initial_alignment.get(robot)
        b_j = self.initial_alignment.get(neighbor)
        if b_i is None or b_j is None:
            return None
        return b_j.to_gtsam().between(b_i.to_gtsam())


@dataclass(frozen=True)
class Odometry:
    """``/<robot>/odometry``: the robot's own pose estimate ``T_local_body`` and its covariance Sigma_i."""

    robot: str
    stamp: float
    pose: Pose
    covariance: np.ndarray = field(repr=False)

    def __post_init__(self):
        where = f"Odometry of {self.robot} at stamp {self.stamp}"
        object.__setattr__(self, "covariance", frozen_array(self.covariance, (3, 3), f"{where}: covariance"))


@dataclass(frozen=True)
class Detection:
    """One detection: ``position`` [m] in the robot's body frame with a 2x2 covariance [m^2]."""

    class_name: str
    position: np.ndarray
    covariance: np.ndarray = field(repr=False)

    def __post_init__(self):
        object.__setattr__(self, "position", frozen_array(self.position, (2,), "Detection.position"))
        object.__setattr__(self, "covariance", frozen_array(self.covariance, (2, 2), "Detection.covariance"))


@dataclass(frozen=True)
class Detections:
    """``/<robot>/detections`` for one frame (may be empty)."""

    robot: str
    stamp: float
    detections: tuple[Detection, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "detections", tuple(self.detections))

    def of_class(self, class_name: str) -> tuple[Detection, ...]:
        return tuple(d for d in self.detections if d.class_name == class_name)


@dataclass(frozen=True)
class GroundTruthPoses:
    """``/groundtruth/poses``: true robot poses ``T_world_body``."""

    stamp: float
    poses: Mapping[str, Pose]

    def __post_init__(self):
        object.__setattr__(self, "poses", MappingProxyType(dict(self.poses)))


@dataclass(frozen=True)
class GroundTruthObject:
    """One true object, in the world frame. ``observed_by`` lists the robots whose sensors saw it."""

    id: str
    class_name: str
    position: np.ndarray
    observed_by: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(
            self, "position", frozen_array(self.position, (2,), f"ground-truth object {self.id}: position")
        )
        object.__setattr__(self, "observed_by", tuple(self.observed_by))


@dataclass(frozen=True)
class GroundTruthObjects:
    """``/groundtruth/objects`` for one frame."""

    stamp: float
    objects: tuple[GroundTruthObject, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "objects", tuple(self.objects))


@dataclass(frozen=True)
class Track:
    """One confirmed track in the robot's local frame with its 4x4 (x, y, vx, vy) covariance."""

    id: str
    position: np.ndarray
    velocity: np.ndarray
    covariance: np.ndarray = field(repr=False)

    def __post_init__(self):
        for name, shape in (("position", (2,)), ("velocity", (2,)), ("covariance", (4, 4))):
            object.__setattr__(self, name, frozen_array(getattr(self, name), shape, f"track {self.id}: {name}"))


@dataclass(frozen=True)
class Tracks:
    """``/<robot>/tracks`` for one frame."""

    robot: str
    stamp: float
    tracks: tuple[Track, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "tracks", tuple(self.tracks))


@dataclass(frozen=True)
class FrameAlignment:
    """``/<robot>/alignment/<neighbor>``: the estimate of ``T_i^j`` and its covariance Sigma_i^j."""

    robot: str
    neighbor: str
    stamp: float
    transform: Pose
    covariance: np.ndarray = field(repr=False)

    def __post_init__(self):
        where = f"alignment of {self.robot} to {self.neighbor} at stamp {self.stamp}"
        object.__setattr__(self, "covariance", frozen_array(self.covariance, (3, 3), f"{where}: covariance"))
