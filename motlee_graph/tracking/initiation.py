"""How a track row begins or begins again, in the robot's local frame.

* :meth:`TrackInitiator.start`: a detection that explains no track starts a *tentative* track
  ``<prefix>.<n>`` (confirmed at once when ``confirm_hits <= 1``);
* :meth:`TrackInitiator.adopt`: a local copy of a neighbour's confirmed track (its state and covariance
  already in this robot's frame), under the neighbour's team-wide id;
* :meth:`TrackInitiator.reacquire`: a lost track that a measurement explains restarts there, keeps its id and
  must be confirmed again; its state before is kept, to be restored if that never happens. Its velocity is
  the one over the gap (observation-centric, :mod:`.identity`) or zero.

A track that starts at a measurement z with covariance R [m^2] has the state ``(z, 0, 0)`` [m, m/s] and the
covariance ``blkdiag(R, sigma_v^2 I)``, sigma_v = ``initial_speed_sigma`` [m/s].
"""

from __future__ import annotations

import numpy as np

from ..config import TrackerConfig
from ..transport.messages import TrackExchange
from .bank import TrackBank
from .identity import gap_restart

__all__ = ["TrackInitiator", "initial_covariance"]


def initial_covariance(position_covariance: np.ndarray, speed_sigma: float) -> np.ndarray:
    """``blkdiag(R, speed_sigma^2 I)`` (4, 4) for a track starting at a measurement of covariance R (2, 2)."""
    out = np.zeros((4, 4))
    out[:2, :2] = position_covariance
    out[2, 2] = out[3, 3] = speed_sigma**2
    return out


class TrackInitiator:
    """Starts rows of a :class:`TrackBank`; owns the number of the next id ``<id_prefix>.<n>``."""

    def __init__(self, id_prefix: str, config: TrackerConfig):
        self.id_prefix = id_prefix
        self.confirm_hits = config.confirm_hits if config.confirmation == "hits" else 2**31
        self.speed_sigma = config.initial_speed_sigma
        self.gap_velocity = config.reacquire_velocity == "gap"
        self.acceleration_noise = config.acceleration_noise
        self.next_number = 0

    def start(
        self, bank: TrackBank, points: np.ndarray, covariances: np.ndarray, stamp: float, score: float = 0.0
    ) -> None:
        """Tentative tracks at (n, 2) ``points`` with (n, 2, 2) ``covariances``, one hit each, track score
        ``score``."""
        n = len(points)
        states = np.zeros((n, 4))
        states[:, :2] = points
        initial = np.stack([initial_covariance(c, self.speed_sigma) for c in covariances])
        ids = [f"{self.id_prefix}.{self.next_number + i}" for i in range(n)]
        self.next_number += n
        confirmed = np.full(n, self.confirm_hits <= 1)
        bank.append(
            ids,
            states,
            initial,
            hits=np.ones(n, dtype=np.int64),
            staleness=np.zeros(n, dtype=np.int64),
            confirmed=confirmed,
            established=confirmed,
            created=stamp,
            scores=score,
        )

    @staticmethod
    def adopt(bank: TrackBank, exchange: TrackExchange, row: int, stamp: float) -> int:
        """A confirmed copy of ``exchange``'s row ``row`` under its id; returns the new local row."""
        (local_row,) = bank.append(
            [exchange.ids[row]],
            exchange.states[row][None],
            exchange.covariances[row][None],
            hits=np.array([exchange.hits[row]]),
            staleness=np.array([exchange.staleness[row]]),
            confirmed=np.array([True]),
            established=np.array([True]),
            created=stamp,
            own_seen=False,
        )
        return int(local_row)

    def reacquire(
        self, bank: TrackBank, row: int, point: np.ndarray, covariance: np.ndarray, stamp: float | None = None
    ) -> None:
        """Restart lost row ``row`` at ``point`` (2,) with ``covariance`` (2, 2) at ``stamp`` [s]: id kept, to be
        confirmed again, its alignment-error sensitivity cleared; the state before is backed up (once). With
        ``reacquire_velocity`` "gap" and a ``stamp`` the velocity is the one over the gap
        (:func:`.identity.gap_restart`), else zero."""
        restart = None
        if self.gap_velocity and stamp is not None:
            restart = gap_restart(bank, row, point, covariance, stamp, self.acceleration_noise, self.speed_sigma)
        if not bank.has_backup[row]:
            bank.backup_states[row] = bank.states[row]
            bank.backup_covariances[row] = bank.covariances[row]
            bank.backup_bias_sensitivity[row] = bank.bias_sensitivity[row]
            bank.has_backup[row] = True
        bank.bias_sensitivity[row] = 0.0
        if restart is None:
            bank.states[row] = [point[0], point[1], 0.0, 0.0]
            bank.covariances[row] = initial_covariance(covariance, self.speed_sigma)
        else:
            bank.states[row], bank.covariances[row] = restart
        bank.hits[row] = 0
        bank.confirmed[row] = False
        bank.staleness[row] = 0
