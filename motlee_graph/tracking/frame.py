"""One frame's working state of a tracker, from ``begin_frame`` to the end of ``fuse``.

Everything is in the robot's local (odometry) frame [m, m^2]. :class:`FrameState` holds this robot's
detections of the frame and, per track row (grown with adoptions, filtered with deletions, in step with the
:class:`~motlee_graph.tracking.bank.TrackBank`):

* this robot's measurement of the track, ``z~_i`` with R~_i (fusion) and G R_i G^T (alignment);
* the KCF sums (:mod:`motlee_graph.tracking.kcf`): ``w = sum_j R~_j^-1 z~_j`` (``info_vectors``),
  ``W = sum_j R~_j^-1`` (``info_matrices``) and the consensus term ``sum_j (x_j^+ - x_i^+)``;
* whether anybody observed it, and the least staleness (frames) a neighbour reported for it.
"""

from __future__ import annotations

import numpy as np

from .measurements import LocalDetections, information_form

__all__ = ["FrameState"]

_FAR = np.iinfo(np.int64).max // 4

# per-row field: (shape of one row, dtype, initial value)
_ROW_FIELDS = {
    "own_points": ((2,), float, np.nan),  # z~_i
    "own_covariances": ((2, 2), float, 0.0),  # R~_i, for fusion
    "own_noise": ((2, 2), float, 0.0),  # G R G^T, for alignment
    "own_observed": ((), bool, False),  # this robot measured the track
    "own_fused": ((), bool, False),  # its measurement enters the KCF sums (not when it restarted the track)
    "reinitialised": ((), bool, False),  # a lost track re-acquired this frame
    "info_vectors": ((2,), float, 0.0),
    "info_matrices": ((2, 2), float, 0.0),
    "consensus": ((4,), float, 0.0),
    "observed": ((), bool, False),  # by anybody
    "neighbor_staleness": ((), np.int64, _FAR),
}


def _rows(n: int) -> dict[str, np.ndarray]:
    # np.zeros where the fill is zero: the same arrays, without np.full's Python-level work (a frame makes 11)
    return {
        name: np.zeros((n, *shape), dtype=dtype) if fill == 0 else np.full((n, *shape), fill, dtype=dtype)
        for name, (shape, dtype, fill) in _ROW_FIELDS.items()
    }


class FrameState:
    """The frame at ``stamp`` [s]: ``detections`` (:class:`LocalDetections`), ``unassigned`` (those that explain
    no track so far), ``prior_staleness`` (each track's staleness as the frame opened, what neighbours are
    told) and the per-row arrays named in the module docstring."""

    own_points: np.ndarray
    own_covariances: np.ndarray
    own_noise: np.ndarray
    own_observed: np.ndarray
    own_fused: np.ndarray
    reinitialised: np.ndarray
    info_vectors: np.ndarray
    info_matrices: np.ndarray
    consensus: np.ndarray
    observed: np.ndarray
    neighbor_staleness: np.ndarray

    def __init__(
        self,
        stamp: float | None,
        n_tracks: int,
        detections: LocalDetections,
        prior_staleness: np.ndarray,
    ):
        self.stamp = stamp
        self.detections = detections
        self.unassigned: list[int] = []
        self.prior_staleness = prior_staleness
        for name, values in _rows(n_tracks).items():
            setattr(self, name, values)

    @classmethod
    def before_first(cls) -> FrameState:
        """The state before any frame: no stamp, no tracks, no detections."""
        return cls(None, 0, LocalDetections.empty(), np.zeros(0, dtype=np.int64))

    def grow(self, n: int) -> None:
        """Add fresh rows up to ``n`` (tracks adopted this frame)."""
        extra = n - len(self.observed)
        if extra <= 0:
            return
        for name, pad in _rows(extra).items():
            setattr(self, name, np.concatenate([getattr(self, name), pad]))

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the rows where ``mask`` is true (tracks deleted)."""
        for name in _ROW_FIELDS:
            setattr(self, name, getattr(self, name)[mask])

    def record_own(self, track: int, detection: int) -> None:
        """This robot's detection ``detection`` measures track row ``track``."""
        d = self.detections
        self.own_points[track] = d.points[detection]
        self.own_covariances[track] = d.covariances[detection]
        self.own_noise[track] = d.noise[detection]
        self.own_observed[track] = True
        self.own_fused[track] = True

    def restarted(self, row: int) -> None:
        """Row ``row`` was re-acquired: the measurement is its new state, not information to fuse."""
        self.own_fused[row] = False
        self.reinitialised[row] = True

    def add_own_information(self) -> None:
        """Sum this robot's measurements into the KCF sums; every track it measured is observed."""
        own = self.own_fused
        if own.any():
            vectors, matrices = information_form(self.own_points[own], self.own_covariances[own])
            self.info_vectors[own] += vectors
            self.info_matrices[own] += matrices
        self.observed |= self.own_observed

    def add_information(self, row: int, vector: np.ndarray, matrix: np.ndarray) -> None:
        """Sum one measurement ``(R~^-1 z~, R~^-1)`` into row ``row``'s KCF sums."""
        self.info_vectors[row] += vector
        self.info_matrices[row] += matrix
        self.observed[row] = True

    def add_rows(self, exchange, foreign: np.ndarray, rows: np.ndarray, mixed: np.ndarray, states: np.ndarray):
        """Add what a neighbour's ``exchange`` (a TrackExchange) carries in its rows ``foreign`` to the local
        ``rows``' KCF sums, all at once: the consensus term ``x_j^+ - x_i^+`` where ``mixed`` (``states`` the
        local priors), the least staleness, and the information of the rows it observed. A local row appears at
        most once per exchange, so each element gets the single addition it would row by row. Returns the
        observed ``(rows, foreign)``."""
        self.consensus[rows[mixed]] += exchange.states[foreign[mixed]] - states[rows[mixed]]
        self.neighbor_staleness[rows] = np.minimum(self.neighbor_staleness[rows], exchange.staleness[foreign])
        seen = exchange.observed[foreign]
        foreign, rows = foreign[seen], rows[seen]
        self.info_vectors[rows] += exchange.info_vectors[foreign]
        self.info_matrices[rows] += exchange.info_matrices[foreign]
        self.observed[rows] = True
        return rows, foreign

    def own_measured(self, n: int) -> np.ndarray:
        """(n,) whether this robot measured each of ``n`` rows; rows past this frame's (tracks it started from
        its own detections) count as measured."""
        return np.concatenate([self.own_observed, np.ones(n - len(self.own_observed), dtype=bool)])
