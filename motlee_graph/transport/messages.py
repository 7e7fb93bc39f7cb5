"""Messages robots exchange (frozen dataclasses). The wire format (:mod:`motlee_graph.transport.wire`) encodes them.

Robots talk to each other only through these:

* :class:`TrackExchange` — the Kalman-Consensus filter message of the paper, ``(x^+, u, U, id)`` for each of
  the sender's tracks, already transformed into the receiver's local frame (one batch per frame and
  receiver, so that its arrays are stacked per track).
* :class:`MapShare` — the sender's local landmark map and its odometry, sent at the map-sharing rate, for
  frame alignment, with the sender's estimates of its frame alignments (:class:`AlignmentEntry`), from
  which receivers estimate the team's alignments jointly (:mod:`motlee_graph.alignment.team`).
* :class:`Hello` — announces a (re)started robot, so that neighbours re-share their tracks and maps.

Arrays are read-only. Frames: "receiver frame" is the receiver's local (odometry) frame; "sender frame" is
the sender's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..io.messages import Pose, frozen_array

__all__ = ["AlignmentEntry", "Hello", "LandmarkEntry", "MapShare", "TrackExchange"]


def _frozen_rows(values, n: int, dtype, name: str) -> np.ndarray:
    """A read-only copy of ``values`` as ``dtype``, exactly of shape (n,); ValueError naming ``name`` if not."""
    if type(values) is np.ndarray and values.dtype == dtype and values.shape == (n,):
        array = values.copy()  # the common case: the same copy as below, without the conversion
        array.setflags(write=False)
        return array
    try:
        array = np.array(values, dtype=dtype)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: expected {n} values of type {np.dtype(dtype)}: {error}") from None
    if array.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got shape {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class TrackExchange:
    """The KCF message from ``sender`` (robot i) to ``receiver`` (robot j) at one frame.

    For N tracks of the sender:

    * ``states`` (N, 4): the prior ``x^+ = (x, y, vx, vy)`` mapped into the receiver's frame with T_i^j.
    * ``covariances`` (N, 4, 4): ``P^+`` in the receiver's frame, including the alignment uncertainty
      Sigma_i^j (used to adopt new tracks and for track-to-track association).
    * ``observed`` (N,): whether the sender measured the track this frame.
    * ``info_vectors`` (N, 2) and ``info_matrices`` (N, 2, 2): the measurement in information form in the
      receiver's frame, ``R~_j^-1 z~_j`` and ``R~_j^-1``; the paper's ``u = H^T R~_j^-1 z~_j`` and
      ``U = H^T R~_j^-1 H``. Zero where not observed.
    * ``measurements`` (N, 2) and ``measurement_covariances`` (N, 2, 2): the same measurement in the
      *sender's* local frame, ``z~_i`` with its sensor-noise covariance ``G R_i G^T`` (without the sender's
      pose uncertainty), NaN/zero where not observed. Frame alignment uses these as co-visible dynamic
      correspondences: at the stamp of the detection, the drift they would carry is exactly the frame
      misalignment being estimated.
    * ``confirmed``, ``hits``, ``staleness`` (N,): track management; ``staleness`` counts the frames since
      any robot observed the track, as the sender knew it at the end of the previous frame.
    * ``odometry``: the sender's own pose ``T_local_body`` at this frame, or None. Where robots track each
      other, the receiver pairs its sightings of the sender with this (see the graph aligner).
    * ``coupled`` (N,), or None for all: rows the receiver may associate and fuse. The sender leaves out rows
      where its alignment is too uncertain (see ``AlignmentEstimate.coupling_sigma``); their measurements
      still serve frame alignment.
    * ``bias_loadings`` (N, 2, 3), or None: how the alignment error enters each measurement when the sender
      treats it as a *bias* (``alignment_error: bias``). With ``xi ~ N(0, Sigma_i^j)`` the error of the
      sender's T_i^j and ``Sigma_i^j = L L^T``, ``xi = L u`` with ``u ~ N(0, I_3)`` common to every
      measurement of this sender, and the measurement's alignment error is ``Lambda u`` with
      ``Lambda = K L``, K the 2x3 tail-to-tail Jacobian. The information form then holds the rest of the
      noise only, ``R~_j = J R~_i J^T``. None (the paper's eqs. 2-3, ``alignment_error: white``): the
      information form holds ``R~_j = J R~_i J^T + K Sigma_i^j K^T``. Zero where not observed.

    The alignment uncertainty Sigma_i^j enters ``covariances`` on the position and velocity blocks (the
    heading error rotates the velocity too), either way.
    """

    sender: str
    receiver: str
    stamp: float
    ids: tuple[str, ...]
    states: np.ndarray = field(repr=False)
    covariances: np.ndarray = field(repr=False)
    observed: np.ndarray = field(repr=False)
    info_vectors: np.ndarray = field(repr=False)
    info_matrices: np.ndarray = field(repr=False)
    measurements: np.ndarray = field(repr=False)
    measurement_covariances: np.ndarray = field(repr=False)
    confirmed: np.ndarray = field(repr=False)
    hits: np.ndarray = field(repr=False)
    staleness: np.ndarray = field(repr=False)
    odometry: Pose | None = None
    coupled: np.ndarray | None = field(default=None, repr=False)
    bias_loadings: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        try:
            self._freeze()
        except ValueError as error:
            # Named here, only when it fails: formatting the stamp costs more than a valid message's checks.
            raise ValueError(f"TrackExchange {self.sender}->{self.receiver} at stamp {self.stamp}: {error}") from None

    def _freeze(self) -> None:
        """Validate the arrays and store read-only copies (ValueError naming the field)."""
        n = len(self.ids)
        if self.bias_loadings is not None:
            object.__setattr__(self, "bias_loadings", frozen_array(self.bias_loadings, (n, 2, 3), "bias_loadings"))
        if self.coupled is not None:
            coupled = _frozen_rows(self.coupled, n, bool, "coupled")
            object.__setattr__(self, "coupled", None if coupled.all() else coupled)
        object.__setattr__(self, "ids", tuple(self.ids))
        for name, shape in (
            ("states", (n, 4)),
            ("covariances", (n, 4, 4)),
            ("info_vectors", (n, 2)),
            ("info_matrices", (n, 2, 2)),
            ("measurements", (n, 2)),
            ("measurement_covariances", (n, 2, 2)),
        ):
            object.__setattr__(self, name, frozen_array(getattr(self, name), shape, name))
        for name, dtype in (("observed", bool), ("confirmed", bool), ("hits", np.int64), ("staleness", np.int64)):
            object.__setattr__(self, name, _frozen_rows(getattr(self, name), n, dtype, name))

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class LandmarkEntry:
    """One landmark of a local map, in the map owner's local frame.

    ``position`` [m] and ``covariance`` (2x2, m^2) are the map's estimate; ``last_seen`` is the stamp [s]
    of its latest detection and ``recency`` the paper's l, the number of frames since then (>= 1).
    ``observation``/``observation_covariance``/``observation_count``/``observation_stamp`` summarise only
    the detections made since the previous map share (the new information), or are None when there
    were none.
    """

    id: str
    position: np.ndarray
    covariance: np.ndarray = field(repr=False)
    last_seen: float
    recency: int
    observation: np.ndarray | None = None
    observation_covariance: np.ndarray | None = field(default=None, repr=False)
    observation_count: int = 0
    observation_stamp: float | None = None

    def __post_init__(self):
        where = f"landmark {self.id}"
        object.__setattr__(self, "position", frozen_array(self.position, (2,), f"{where}: position"))
        object.__setattr__(self, "covariance", frozen_array(self.covariance, (2, 2), f"{where}: covariance"))
        if self.observation is not None:
            object.__setattr__(self, "observation", frozen_array(self.observation, (2,), f"{where}: observation"))
            object.__setattr__(
                self,
                "observation_covariance",
                frozen_array(self.observation_covariance, (2, 2), f"{where}: observation_covariance"),
            )


@dataclass(frozen=True)
class AlignmentEntry:
    """The sender k's estimate of ``T_k^j`` (``transform``: maps points from k's local frame into neighbour
    j's) at ``stamp`` [s], its smoother's fused with the team's (:mod:`motlee_graph.alignment.team`):
    ``covariance`` Sigma_k^j (3x3, right perturbation, x y theta) and ``rate``, the covariance it gains per
    second until its next estimate [per s].
    ``trusted``: whether k relies on it (validated or uncontested)."""

    neighbor: str
    stamp: float
    transform: Pose
    covariance: np.ndarray = field(repr=False)
    rate: np.ndarray = field(repr=False)
    trusted: bool = True

    def __post_init__(self):
        where = f"alignment entry for {self.neighbor} at stamp {self.stamp}"
        object.__setattr__(self, "covariance", frozen_array(self.covariance, (3, 3), f"{where}: covariance"))
        object.__setattr__(self, "rate", frozen_array(self.rate, (3, 3), f"{where}: rate"))
        object.__setattr__(self, "trusted", bool(self.trusted))


@dataclass(frozen=True)
class MapShare:
    """The sender's landmark map and odometry at ``stamp``, for frame alignment.

    ``odometry``/``odometry_covariance`` are the sender's ``T_local_body`` and its right-perturbation
    covariance Sigma; receivers use how Sigma grows to model how the frame alignment drifts.
    ``alignments`` are the sender's smoothed estimates of its alignments to its neighbours, one per
    neighbour at most.
    """

    sender: str
    stamp: float
    landmarks: tuple[LandmarkEntry, ...]
    odometry: Pose
    odometry_covariance: np.ndarray = field(repr=False)
    alignments: tuple[AlignmentEntry, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "landmarks", tuple(self.landmarks))
        object.__setattr__(self, "alignments", tuple(self.alignments))
        where = f"MapShare from {self.sender} at stamp {self.stamp}: odometry_covariance"
        object.__setattr__(self, "odometry_covariance", frozen_array(self.odometry_covariance, (3, 3), where))


@dataclass(frozen=True)
class Hello:
    """A robot (re)joining the team at ``stamp``; neighbours answer by re-sharing tracks and maps."""

    sender: str
    stamp: float
