"""The local bank of tracks X_i(k) of one robot, held as stacked arrays for speed.

Row t holds track t:

* ``ids``: unique across the team; ``states`` (x, y, vx, vy) in the robot's local frame [m, m/s] and
  ``covariances`` P (4x4);
* ``hits``: frames in which some robot observed it since it was (re)acquired; ``staleness``: frames since
  any robot last observed it; ``created``: creation stamp [s];
* ``confirmed``: passed confirmation since its last (re)acquisition (reported while not lost);
  ``established``: was confirmed at least once (then it is kept, lost, for re-identification);
* ``backup_states``/``backup_covariances``/``has_backup``: a lost track's state before a tentative
  re-acquisition, restored if the re-acquisition is not confirmed;
* ``seen_positions`` (n, 2), ``seen_covariances`` (n, 2, 2), ``seen_stamps`` [s]: the track's updated position and
  its covariance the last time some robot observed it (the observation-centric re-update on return,
  :mod:`.identity`); ``own_seen``: this robot measured it in its last frame;
* ``existence``: for a lost track, the probability that its object is still unaccounted for, i.e. not the
  object of a track confirmed since it was lost (:func:`~.reidentification.account_for_newcomers`);
  1 while the track is observed;
* ``scores``: the sequential log-likelihood ratio of the track (target against false alarm, :mod:`.scoring`)
  since its last (re)acquisition, and ``score_peaks`` its running maximum since then;
* ``bias_sensitivity`` (n, k, 4, 3): the consider part of the state's error, one slot per neighbour in
  ``bias_senders``. The state's error is ``e + sum_s S_s u_s``, with ``e ~ N(0, P)`` and ``u_s ~ N(0, I_3)``
  the unit alignment error of neighbour s (``xi_s = L_s u_s``, see ``TrackExchange.bias_loadings``), so
  the full covariance is ``P + sum_s S_s S_s^T`` (:meth:`TrackBank.total_covariances`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TrackBank"]

_FIELDS = (
    "states",
    "covariances",
    "hits",
    "staleness",
    "confirmed",
    "established",
    "created",
    "backup_states",
    "backup_covariances",
    "has_backup",
    "updated_variance",
    "bias_sensitivity",
    "backup_bias_sensitivity",
    "seen_positions",
    "seen_covariances",
    "seen_stamps",
    "own_seen",
    "scores",
    "score_peaks",
    "existence",
)


def position_variance(covariances: np.ndarray) -> np.ndarray:
    """The larger position variance of each (n, 4, 4) track covariance [m^2]."""
    return np.maximum(covariances[:, 0, 0], covariances[:, 1, 1])


@dataclass
class TrackBank:
    ids: list[str] = field(default_factory=list)
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    covariances: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    hits: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    staleness: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    confirmed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    established: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    created: np.ndarray = field(default_factory=lambda: np.zeros(0))
    backup_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    backup_covariances: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    has_backup: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    updated_variance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Position variance [m^2] (larger diagonal entry) of P right after the last update with an observation."""
    bias_senders: list[str] = field(default_factory=list)
    bias_sensitivity: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4, 3)))
    backup_bias_sensitivity: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4, 3)))
    seen_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    seen_covariances: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    seen_stamps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    own_seen: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    score_peaks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    existence: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.ids)

    def index(self) -> dict[str, int]:
        return {track_id: row for row, track_id in enumerate(self.ids)}

    def append(
        self,
        ids: list[str],
        states: np.ndarray,
        covariances: np.ndarray,
        *,
        hits: np.ndarray,
        staleness: np.ndarray,
        confirmed: np.ndarray,
        established: np.ndarray,
        created: float,
        own_seen: bool = True,
        scores: np.ndarray | float = 0.0,
    ) -> np.ndarray:
        """Add tracks; returns their row indices. ``own_seen``: whether this robot measured them (it started
        them at its detections); ``scores``: their initial track scores."""
        n = len(ids)
        start = len(self.ids)
        scores = np.broadcast_to(np.asarray(scores, dtype=float), (n,))
        self.ids.extend(ids)
        states = np.asarray(states, dtype=float).reshape(n, 4)
        covariances = np.asarray(covariances, dtype=float).reshape(n, 4, 4)
        new = {
            "states": states,
            "covariances": covariances,
            "hits": np.asarray(hits, dtype=np.int64).reshape(n),
            "staleness": np.asarray(staleness, dtype=np.int64).reshape(n),
            "confirmed": np.asarray(confirmed, dtype=bool).reshape(n),
            "established": np.asarray(established, dtype=bool).reshape(n),
            "created": np.full(n, created),
            "backup_states": states.copy(),
            "backup_covariances": covariances.copy(),
            "has_backup": np.zeros(n, dtype=bool),
            "updated_variance": position_variance(covariances),
            "bias_sensitivity": np.zeros((n, len(self.bias_senders), 4, 3)),
            "backup_bias_sensitivity": np.zeros((n, len(self.bias_senders), 4, 3)),
            "seen_positions": states[:, :2].copy(),
            "seen_covariances": covariances[:, :2, :2].copy(),
            "seen_stamps": np.full(n, created),
            "own_seen": np.full(n, own_seen),
            "scores": scores.copy(),
            "score_peaks": scores.copy(),
            "existence": np.ones(n),
        }
        for name in _FIELDS:
            setattr(self, name, np.concatenate([getattr(self, name), new[name]]))
        return np.arange(start, len(self.ids))

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the rows where ``mask`` is true."""
        self.ids = [track_id for track_id, kept in zip(self.ids, mask, strict=True) if kept]
        for name in _FIELDS:
            setattr(self, name, getattr(self, name)[mask])

    def bias_slot(self, sender: str) -> int:
        """The slot of ``sender``'s alignment error in ``bias_sensitivity`` (added, zero, when new)."""
        if sender not in self.bias_senders:
            self.bias_senders.append(sender)
            pad = np.zeros((len(self.ids), 1, 4, 3))
            self.bias_sensitivity = np.concatenate([self.bias_sensitivity, pad], axis=1)
            self.backup_bias_sensitivity = np.concatenate([self.backup_bias_sensitivity, pad], axis=1)
        return self.bias_senders.index(sender)

    def total_covariances(self, rows=slice(None), *, exclude: str | None = None) -> np.ndarray:
        """``P + sum_s S_s S_s^T`` of ``rows``: the covariance of the state's whole error [m^2, m^2/s^2].

        ``exclude`` leaves out neighbour s's term: to compare a track with s's own data, whose error carries
        the same u_s (and whose covariance includes Sigma_s already), so that it is not counted twice.
        """
        sensitivity = self.bias_sensitivity[rows]
        if exclude in self.bias_senders:
            slots = [slot for slot, sender in enumerate(self.bias_senders) if sender != exclude]
            sensitivity = sensitivity[:, slots]
        if not sensitivity.shape[1]:
            return self.covariances[rows]
        return self.covariances[rows] + np.einsum("nkia,nkja->nij", sensitivity, sensitivity)

    def difference_covariances(self, a_rows: np.ndarray, b_rows: np.ndarray) -> np.ndarray:
        """Covariance of ``x_a - x_b`` for pairs of rows: ``P_a + P_b + sum_s (S_a,s - S_b,s)(...)^T``.

        A bias the two tracks share cancels in their difference.
        """
        shared = self.bias_sensitivity[a_rows] - self.bias_sensitivity[b_rows]
        out = self.covariances[a_rows] + self.covariances[b_rows]
        if shared.shape[1]:
            out = out + np.einsum("nkia,nkja->nij", shared, shared)
        return out
