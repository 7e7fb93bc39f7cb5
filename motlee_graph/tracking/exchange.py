"""The KCF messages between robots: the outgoing :class:`TrackExchange` for a neighbour, and what this robot
keeps of the incoming ones.

Outgoing, for neighbour j (tail to tail with the current estimate of T_i^j and Sigma_i^j,
:mod:`motlee_graph.tracking.measurements`): every track's prior ``x^+`` with its whole covariance, mapped
into j's frame, and this frame's measurement ``(u, U) = (R~_j^-1 z~_j, R~_j^-1)`` of the tracks this robot
observed. With ``alignment_error`` "white", ``R~_j = J R~_i J^T + K Sigma_i^j K^T`` (eqs. 2-3); with "bias",
``R~_j = J R~_i J^T`` and the error travels as ``Lambda = K L``, ``L L^T = Sigma_i^j``. The measurement also
goes in the sender's frame with its sensor noise alone (G R G^T), for frame alignment.

Incoming, per frame: :class:`Intake` collects what the fusion took from the neighbours' rows; it yields
:class:`NeighborSightings` (the neighbours' detections, for the aligners) and :class:`CoObservations` (the
tracks both robots measured: the dynamic correspondences).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import gtsam
import numpy as np

from ..config import TrackerConfig
from ..geometry import pose_jacobians, rotation
from ..io.messages import Pose
from ..transport.messages import TrackExchange
from ..types import DynamicCorrespondence
from .bank import TrackBank
from .frame import FrameState
from .gating import largest_sigma, nearest_other_distance
from .measurements import bias_loadings, information_form, to_neighbor_frame, transform_tracks

__all__ = [
    "CoObservations",
    "Intake",
    "NeighborSightings",
    "alignment_policy",
    "build_exchange",
    "check_incoming",
    "unambiguous",
]

_STAMP_TOLERANCE = 1e-3  # [s]


def alignment_policy(config: TrackerConfig, smoothed: bool) -> tuple[float | None, str]:
    """``(coupling_sigma, alignment_error)`` for a neighbour's estimate of T_i^j, from the tracker's config.

    A smoothed estimate's error drifts slowly and its covariance is a marginal: by default it is carried as a
    bias and gates the coupling. A realignment's error jumps and its covariance is a heuristic: white noise,
    no gate.
    """
    error = config.alignment_error
    if error == "auto":
        error = "bias" if smoothed else "white"
    return (config.coupling_sigma if smoothed else None), error


def build_exchange(
    robot: str,
    neighbor: str,
    bank: TrackBank,
    frame: FrameState,
    alignment: gtsam.Pose2,
    alignment_covariance: np.ndarray | None,
    odometry: Pose | None,
    *,
    coupled: bool,
    coupling_sigma: float | None,
    alignment_error: str,
    held: np.ndarray | None = None,
    release: float = 1.0,
) -> TrackExchange:
    """Robot ``robot``'s message for ``neighbor`` at ``frame``: ``alignment`` is T_i^j, its covariance Sigma_i^j;
    ``coupled`` and ``coupling_sigma`` choose the rows the receiver may fuse (:func:`_coupled_rows`)."""
    if alignment_error not in ("white", "bias"):
        raise ValueError(f"{robot}: alignment_error must be 'white' or 'bias', got {alignment_error!r}")
    n = len(bank)
    as_bias = alignment_error == "bias" and alignment_covariance is not None
    states, covariances = transform_tracks(alignment, alignment_covariance, bank.states, bank.total_covariances())
    info_vectors = np.zeros((n, 2))
    info_matrices = np.zeros((n, 2, 2))
    loadings = np.zeros((n, 2, 3)) if as_bias else None
    observed = frame.own_observed
    if observed.any():
        points_j, covs_j = to_neighbor_frame(
            alignment,
            None if as_bias else alignment_covariance,
            frame.own_points[observed],
            frame.own_covariances[observed],
        )
        info_vectors[observed], info_matrices[observed] = information_form(points_j, covs_j)
        if as_bias:
            loadings[observed] = bias_loadings(alignment, alignment_covariance, frame.own_points[observed])
    return TrackExchange(
        sender=robot,
        receiver=neighbor,
        stamp=frame.stamp,
        ids=tuple(bank.ids),
        states=states,
        covariances=covariances,
        observed=observed,
        info_vectors=info_vectors,
        info_matrices=info_matrices,
        measurements=frame.own_points,
        measurement_covariances=frame.own_noise,
        confirmed=bank.confirmed,
        hits=bank.hits,
        staleness=frame.prior_staleness,
        odometry=odometry,
        coupled=_coupled_rows(bank.states, alignment, alignment_covariance, coupled, coupling_sigma, held, release),
        bias_loadings=loadings,
    )


def _coupled_rows(
    states: np.ndarray,
    alignment: gtsam.Pose2,
    alignment_covariance: np.ndarray | None,
    coupled: bool,
    coupling_sigma: float | None,
    held: np.ndarray | None = None,
    release: float = 1.0,
) -> np.ndarray:
    """(n,) the rows to couple: all or none by ``coupled``; with ``coupling_sigma`` [m], those where the largest
    standard deviation of ``K Sigma_i^j K^T`` (the alignment error projected at the track) is within it, or,
    for the rows ``held`` (coupled in the previous message), within ``release`` times it: a hysteresis, so that
    a track whose projected error hovers at the bound is not coupled and dropped frame by frame."""
    n = len(states)
    if not (coupled and coupling_sigma is not None and alignment_covariance is not None and n):
        return np.full(n, coupled)
    jac = pose_jacobians(rotation(alignment.theta()), states[:, :2])
    projected = jac @ alignment_covariance @ jac.swapaxes(1, 2)
    bound = np.full(n, coupling_sigma**2)
    if held is not None:
        bound[held] *= release**2
    return np.linalg.eigvalsh(projected)[:, -1] <= bound


def check_incoming(robot: str, stamp: float, exchanges: Sequence[TrackExchange]) -> None:
    """Raise ValueError unless every exchange is addressed to ``robot`` and is for the frame at ``stamp``."""
    for exchange in exchanges:
        if exchange.receiver != robot:
            raise ValueError(f"{robot}: got a TrackExchange addressed to {exchange.receiver!r}")
        if abs(exchange.stamp - stamp) > _STAMP_TOLERANCE:
            raise ValueError(
                f"{robot}: TrackExchange from {exchange.sender!r} is for stamp {exchange.stamp}, "
                f"not this frame's {stamp}"
            )


@dataclass(frozen=True, eq=False)
class NeighborSightings:
    """What one frame's exchanges carried for frame alignment, per sender, in the *sender's* local frame.

    ``detections`` (m, 2) [m] are the sender's measurements of this frame, ``noise`` (m, 2, 2) [m^2] their
    sensor-noise covariances G R G^T, ``odometry`` the sender's pose (senders that sent one), and ``fused``
    (m,) bool which of the detections this robot's fusion put into one of its tracks (it has decided which
    object each of them is).
    """

    detections: dict[str, np.ndarray] = field(default_factory=dict)
    noise: dict[str, np.ndarray] = field(default_factory=dict)
    odometry: dict[str, Pose] = field(default_factory=dict)
    fused: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class CoObservations:
    """The tracks this robot and a neighbour both measured at ``stamp``, with what the correspondences need
    (copied before track management reorders the rows): per pair, the neighbour, the local track id, this
    robot's measurement and noise (its frame), the neighbour's (its frame), and the fused position."""

    stamp: float | None = None
    rows: tuple[tuple, ...] = ()

    @cached_property
    def correspondences(self) -> list[DynamicCorrespondence]:
        """The co-visible dynamic correspondences (built on first access)."""
        return [DynamicCorrespondence(row[0], self.stamp, *row[1:]) for row in self.rows]


class Intake:
    """What one frame's fusion takes from the neighbours' exchanges, as it goes.

    State: ``lost_before`` (n,) which local rows were lost (and not re-acquired by this robot) before fusing,
    grown with the adopted rows; ``adopted`` local rows; per sender, ``mapped`` (rows paired with a local
    track or adopted) and ``fused`` (those of them it measured); ``co_observed`` (local row, foreign row,
    exchange) for rows both robots measured; ``biased`` (local row, bias slot, W_j Lambda_j) for the consider
    update.
    """

    def __init__(self, exchanges: Sequence[TrackExchange], lost_before: np.ndarray):
        self.exchanges = exchanges
        self.lost_before = lost_before
        self.adopted: list[int] = []
        self.mapped: dict[str, set[int]] = {e.sender: set() for e in exchanges}
        self.fused: dict[str, list[int]] = {e.sender: [] for e in exchanges}
        self.co_observed: list[tuple[int, int, TrackExchange]] = []
        self.biased: list[tuple[int, int, np.ndarray]] = []

    def take_rows(self, exchange: TrackExchange, rows: list[int]) -> None:
        """Note ``exchange``'s ``rows`` as mapped this frame, and those the sender observed as fused, in order."""
        self.mapped[exchange.sender].update(rows)
        observed = exchange.observed.tolist()
        self.fused[exchange.sender].extend(row for row in rows if observed[row])

    def adopt(self, local_row: int) -> None:
        self.adopted.append(local_row)
        self.lost_before = np.append(self.lost_before, False)

    def weighted_loadings(self, shape: tuple[int, int]) -> np.ndarray:
        """(n, k, 2, 3) ``W_j Lambda_j`` per local row and bias slot, for :func:`~.kcf.consider_update`."""
        out = np.zeros((*shape, 2, 3))
        for row, slot, weighted in self.biased:
            out[row, slot] += weighted
        return out

    def sightings(self) -> NeighborSightings:
        exchanges = self.exchanges
        fused: dict[str, np.ndarray] = {}
        for exchange in exchanges:
            rows = np.zeros(len(exchange.observed), dtype=bool)
            rows[self.fused[exchange.sender]] = True
            fused[exchange.sender] = rows[exchange.observed]
        return NeighborSightings(
            detections={e.sender: e.measurements[e.observed] for e in exchanges},
            noise={e.sender: e.measurement_covariances[e.observed] for e in exchanges},
            odometry={e.sender: e.odometry for e in exchanges if e.odometry is not None},
            fused=fused,
        )

    def co_observations(self, bank: TrackBank, frame: FrameState, margin: float | None = None) -> CoObservations:
        """The rows both robots measured, after the KCF update and before track management; with ``margin``,
        only those whose association is unambiguous under the sender's alignment error (:func:`unambiguous`)."""
        co_observed = [entry for entry in self.co_observed if frame.own_observed[entry[0]]]
        if margin is not None and co_observed:
            co_observed = _unambiguous_rows(co_observed, frame, margin)
        rows = tuple(
            (
                exchange.sender,
                bank.ids[local_row],
                frame.own_points[local_row].copy(),
                frame.own_noise[local_row].copy(),
                exchange.measurements[foreign_row],
                exchange.measurement_covariances[foreign_row],
                bank.states[local_row, :2].copy(),
            )
            for local_row, foreign_row, exchange in co_observed
        )
        return CoObservations(frame.stamp, rows)


def unambiguous(sigma: np.ndarray, own_gap: np.ndarray, neighbor_gap: np.ndarray, margin: float) -> np.ndarray:
    """(n,) whether co-visible pairs are unambiguous: ``margin * sigma <= min(own_gap, neighbor_gap) / 2``.

    ``sigma`` [m] is the largest standard deviation of the sender's alignment error projected at its measurement;
    the gaps [m] the distances from each robot's measurement to its nearest other one in the frame. Under an
    alignment error below ``margin`` sigmas, the neighbour's measurement stays nearer its own object than any
    other object either robot measured, so the association that paired them is the only one the alignment
    allows; a pair made under a looser alignment may be wrong, and fed back into the alignment would pull it
    along. A lone object passes at any sigma.
    """
    return margin * sigma <= 0.5 * np.minimum(own_gap, neighbor_gap)


def _unambiguous_rows(co_observed: list, frame: FrameState, margin: float) -> list:
    """The ``(local row, foreign row, exchange)`` entries (rows this robot measured) that :func:`unambiguous`
    keeps. Exchanges without bias loadings (the neighbour's error carried as white noise) pass whole."""
    by_exchange: dict[int, list[int]] = {}
    for index, (_, _, exchange) in enumerate(co_observed):
        by_exchange.setdefault(id(exchange), []).append(index)
    # this robot's side, once for all senders: each local row's measurement against its other detections
    local_rows = np.array([local_row for local_row, _, _ in co_observed])
    own_gap = nearest_other_distance(frame.detections.points, frame.own_points[local_rows])
    keep = np.ones(len(co_observed), dtype=bool)
    for indices in by_exchange.values():
        exchange = co_observed[indices[0]][2]
        if exchange.bias_loadings is None:
            continue
        foreign = np.array([co_observed[i][1] for i in indices])
        measured = np.flatnonzero(exchange.observed & np.isfinite(exchange.measurements).all(axis=1))
        neighbor_gap = np.full(len(exchange.observed), np.inf)
        neighbor_gap[measured] = nearest_other_distance(exchange.measurements[measured])
        loadings = exchange.bias_loadings[foreign]
        sigma = largest_sigma(loadings @ loadings.swapaxes(1, 2))
        keep[indices] = unambiguous(sigma, own_gap[indices], neighbor_gap[foreign], margin)
    return [entry for entry, kept in zip(co_observed, keep.tolist(), strict=True) if kept]
