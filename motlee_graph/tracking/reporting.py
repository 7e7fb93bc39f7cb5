"""What a robot reports each frame: its confirmed tracks that are not lost nor coasting too long, as the spec's
:class:`Track` entries (local frame, position [m], velocity [m/s], whole 4x4 covariance), and the frame's
provisional tracks: neighbours' rows the fusion left out, shown but never held.

Reported rows: confirmed, staleness below ``coast_frames`` and, with ``report_max_coast_std`` (a standard
deviation [m]), ``P_xx(now) - P_xx(last observed update) <= limit^2`` (larger position variance).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np

from ..config import TrackerConfig
from ..io.messages import Track
from ..transport.messages import TrackExchange
from .association import mahalanobis_squared
from .bank import TrackBank, position_variance

__all__ = ["provisional_tracks", "reported_rows", "reported_tracks"]


def reported_rows(bank: TrackBank, config: TrackerConfig) -> np.ndarray:
    """(n,) bool: the rows this robot reports."""
    limit = config.report_max_coast_std
    rows = bank.confirmed & (bank.staleness < config.coast_frames)
    if limit is not None:
        rows &= position_variance(bank.covariances) - bank.updated_variance <= limit**2
    return rows


def reported_tracks(bank: TrackBank, shown: np.ndarray) -> tuple[Track, ...]:
    """The rows ``shown`` (bool) as Track entries, with their whole covariance ``P + sum_s S_s S_s^T``."""
    rows = np.flatnonzero(shown)
    total = bank.total_covariances(rows)
    return tuple(
        Track(bank.ids[r], bank.states[r, :2], bank.states[r, 2:], cov) for r, cov in zip(rows, total, strict=True)
    )


def provisional_tracks(
    bank: TrackBank,
    shown: np.ndarray,
    exchanges: Sequence[TrackExchange],
    senders: Collection[str],
    mapped: dict[str, set[int]],
    gate: float,
    previous: Collection[str] = (),
) -> tuple[Track, ...]:
    """Neighbours' rows to show this frame without fusing or adopting them (local frame).

    A row of a sender in ``senders`` qualifies when:

    * it is not in ``mapped`` (neither fused nor adopted this frame: it came uncoupled, or unmeasured and
      unknown here);
    * the sender has confirmed it and observed it this frame or one of the two before;
    * this robot holds no track of that id;
    * no ``shown`` local track and no other sender's provisional row explains it (squared Mahalanobis
      distance of the positions within ``gate``). One sender's rows are distinct objects.

    Rows under an id in ``previous`` (the ids shown provisionally last frame) go first, then the others, each
    in sender order: where two senders show one object, it keeps the id it was shown under (a new sender's
    row of it is explained by the shown one), not whichever sender comes first this frame.
    """
    if not senders:
        return ()
    taken = set(bank.ids)
    positions, covariances = bank.states[shown, :2], np.zeros((0, 2, 2))  # what can explain a row
    out: list[Track] = []
    ordered = sorted((e for e in exchanges if e.sender in senders), key=lambda e: e.sender)
    for shown_before, exchange in [(True, e) for e in ordered] + [(False, e) for e in ordered]:
        recent = exchange.observed | (exchange.staleness < 2)
        rows = [
            row
            for row in np.flatnonzero(exchange.confirmed & recent)
            if row not in mapped[exchange.sender]
            and exchange.ids[row] not in taken
            and (exchange.ids[row] in previous) == shown_before
        ]
        if not rows:
            continue
        points = exchange.states[rows, :2]
        point_covariances = exchange.covariances[rows, :2, :2]
        if len(positions):
            # the local tracks' covariances without this sender's bias term (its rows carry it already)
            local_covariances = bank.total_covariances(shown, exclude=exchange.sender)[:, :2, :2]
            candidate_covariances = np.concatenate([local_covariances, covariances])
            costs = mahalanobis_squared(points, point_covariances, positions, candidate_covariances)
            explained = (costs <= gate).any(axis=1)
        else:
            explained = np.zeros(len(rows), dtype=bool)
        for row, skip in zip(rows, explained, strict=True):
            if not skip:
                out.append(
                    Track(
                        exchange.ids[row], exchange.states[row, :2], exchange.states[row, 2:], exchange.covariances[row]
                    )
                )
                taken.add(exchange.ids[row])
        positions = np.concatenate([positions, points[~explained]])
        covariances = np.concatenate([covariances, point_covariances[~explained]])
    return tuple(out)
