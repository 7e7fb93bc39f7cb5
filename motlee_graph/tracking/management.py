"""Track management after the KCF update (distributed, after Casao et al., ICRA 2021): confirm, lose, delete
and merge the rows of a :class:`~motlee_graph.tracking.bank.TrackBank`. Counts are frames; positions are in
the robot's local frame [m].

* :func:`count_frame`: a track some robot observed gets staleness 0 and one more hit, else staleness
  ``min(own, neighbours') + 1``; it is confirmed at ``confirm_hits`` hits (and then established);
* :func:`lose`: an established track nobody observed for ``coast_frames`` frames is lost: no longer
  reported, velocity forgotten, position a random walk (its id kept for re-identification);
* the rows to delete: tentative ones unobserved for ``tentative_kappa`` frames, established ones unobserved
  for ``kappa``, live ones whose position standard deviation exceeds ``max_position_std``; with the track
  score (:mod:`.scoring`), the score confirms and drops instead of ``confirm_hits``;
* :func:`frame_rules`: ``coast_frames``, ``tentative_kappa`` and ``report_max_coast_std`` for a detector that
  reports what is in view less often than every other frame, and :func:`change_rules`, which moves the rows
  across when they change;
* :class:`FrameClock` and :func:`skip_frames`: a gap in the log counts as the frames it stands for;
* :class:`DuplicateMerger`: two live tracks on top of each other for ``merge_frames`` frames are merged.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from ..config import TrackerConfig
from .association import chi2_gate, solve_2x2_inverse
from .bank import TrackBank, position_variance

__all__ = [
    "DuplicateMerger",
    "FrameClock",
    "change_rules",
    "count_frame",
    "frame_rules",
    "lose",
    "lost_rows",
    "skip_frames",
]

REFERENCE_DETECTION_PROBABILITY = 0.5
"""p_0: the configured frame counts hold for a detector that reports an object in view with at least this
probability per frame (the simulated families measure 0.5-0.6, a person detector at full rate)."""


def frame_rules(config: TrackerConfig, visible_detection_probability: float) -> TrackerConfig:
    """``config`` with ``coast_frames`` and ``tentative_kappa`` for a detector that reports an object in view
    with probability P_D per frame (:attr:`.scoring.DetectorStatistics.visible_detection_probability`).

    A count of n frames without a report is the test "the object is gone", wrong with probability
    ``(1 - P_D)^n`` while it is still in view. Below p_0 (:data:`REFERENCE_DETECTION_PROBABILITY`) both counts
    grow so that this probability stays what the configured count gives at p_0:
    ``n = ceil(n_config ln(1 - p_0) / ln(1 - P_D))``; ``coast_frames`` at most ``kappa``. The gaps between
    measurements grow by the same factor, and with them the position error a velocity error leaves (linear in
    time): ``report_max_coast_std`` is multiplied by it too. At or above p_0, ``config`` itself. A camera that
    reports what is in view in one frame of five (P_D 0.2) coasts 3.1 times as long."""
    p = visible_detection_probability
    if p >= REFERENCE_DETECTION_PROBABILITY:
        return config
    factor = math.log1p(-REFERENCE_DETECTION_PROBABILITY) / math.log1p(-p)
    coast = min(math.ceil(config.coast_frames * factor), config.kappa)
    tentative = math.ceil(config.tentative_kappa * factor)
    report = None if config.report_max_coast_std is None else config.report_max_coast_std * factor
    return replace(config, coast_frames=coast, tentative_kappa=tentative, report_max_coast_std=report)


def change_rules(bank: TrackBank, old: TrackerConfig, new: TrackerConfig) -> None:
    """Move the rows of ``bank`` from the frame counts of ``old`` to those of ``new``: a track that is lost
    only under the new ``coast_frames`` is lost now (:func:`lose`), and one that was lost stays lost (its
    staleness raised to the new count), so that no track comes back from being lost without a measurement."""
    was_lost, now_lost = lost_rows(bank, old.coast_frames), lost_rows(bank, new.coast_frames)
    bank.staleness[was_lost & ~now_lost] = new.coast_frames
    if (becoming_lost := now_lost & ~was_lost).any():
        lose(bank, becoming_lost, new.initial_speed_sigma, forget_velocity=new.lost_velocity_time is None)


def lost_rows(bank: TrackBank, coast_frames: int) -> np.ndarray:
    """(n,) bool: tracks that are lost (established, unobserved for ``coast_frames`` frames)."""
    return bank.established & (bank.staleness >= coast_frames)


def count_frame(
    bank: TrackBank,
    observed: np.ndarray,
    neighbor_staleness: np.ndarray,
    config: TrackerConfig,
    decided: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Count this frame's observations, confirm and lose tracks; returns the (n,) rows to delete.

    ``decided``: the (n,) rows that the track score confirms and drops (:mod:`.scoring`), instead of
    confirming at ``confirm_hits``; a dropped tentative track is deleted, a dropped re-acquisition is lost
    again (its state before restored)."""
    cfg = config
    bank.staleness = np.where(observed, 0, np.minimum(bank.staleness, neighbor_staleness) + 1)
    bank.hits = bank.hits + observed
    if decided is None:
        newly, dropped = ~bank.confirmed & (bank.hits >= cfg.confirm_hits), np.zeros(len(bank), dtype=bool)
    else:
        newly, dropped = ~bank.confirmed & decided[0], ~bank.confirmed & decided[1] & ~decided[0]
    bank.confirmed |= newly
    bank.established |= bank.confirmed
    bank.has_backup &= ~newly  # a confirmed re-acquisition keeps its new state
    returned = dropped & bank.established & (bank.staleness < cfg.coast_frames)
    bank.staleness[returned] = cfg.coast_frames  # lost again, from the state it had before
    becoming_lost = bank.established & (bank.staleness == cfg.coast_frames)
    if becoming_lost.any():
        lose(bank, becoming_lost, cfg.initial_speed_sigma, forget_velocity=cfg.lost_velocity_time is None)
    live = ~lost_rows(bank, cfg.coast_frames)
    position_std = np.sqrt(position_variance(bank.total_covariances()))
    return (
        (~bank.established & ((bank.staleness >= cfg.tentative_kappa) | dropped))
        | (bank.established & (bank.staleness >= cfg.kappa))
        | (live & (position_std > cfg.max_position_std))
    )


class FrameClock:
    """The log's frame period [s], estimated from its stamps, and how many frames a longer step skips.

    The track rules count frames (``coast_frames``, ``kappa``), so a gap in a log (which the spec allows) must
    count as the frames it stands for: otherwise a track coasts with its velocity across an hour-long pause
    and its covariance (growing with dt^3) stops being representable. The period is the median of the last
    ``window`` ordinary steps, so dropped frames and jitter do not move it.
    """

    def __init__(self, window: int = 50, warmup: int = 5):
        self._steps: deque[float] = deque(maxlen=window)
        self._count = 0  # ordinary steps seen (the window holds the last of them)
        self._warmup = warmup
        self._period: float | None = None

    @property
    def period(self) -> float | None:
        """The estimated frame period [s], None until ``warmup`` steps were seen."""
        return self._period

    def missed(self, dt: float) -> int:
        """Frames skipped by a step of ``dt`` [s] beyond the step itself: ``round(dt / period) - 1`` when
        ``dt`` exceeds twice the period, else 0 (and ``dt`` is an ordinary step that updates the period)."""
        if not dt > 0:
            return 0
        if self._period is not None and dt > 2.0 * self._period:
            return int(min(round(dt / self._period), _MAX_MISSED)) - 1
        self._steps.append(dt)
        self._count += 1
        # every tenth step: counted on the steps, since a full window's length no longer changes
        if self._count >= self._warmup and (self._period is None or self._count % 10 == 0):
            self._period = float(np.median(self._steps))
        return 0


_MAX_MISSED = 2**40  # any gap beyond every frame count in the config; keeps the staleness an int64


def skip_frames(bank: TrackBank, missed: int, config: TrackerConfig) -> np.ndarray:
    """Age every track by ``missed`` frames in which nobody observed anything (a gap in the log): the
    established ones that pass ``coast_frames`` are lost; returns the (n,) rows to delete, tentative ones past
    ``tentative_kappa`` and established ones past ``kappa`` (the rules of :func:`count_frame`)."""
    cfg = config
    was_lost = lost_rows(bank, cfg.coast_frames)
    bank.staleness = bank.staleness + missed
    becoming_lost = lost_rows(bank, cfg.coast_frames) & ~was_lost
    if becoming_lost.any():
        lose(bank, becoming_lost, cfg.initial_speed_sigma, forget_velocity=cfg.lost_velocity_time is None)
    return (~bank.established & (bank.staleness >= cfg.tentative_kappa)) | (
        bank.established & (bank.staleness >= cfg.kappa)
    )


def lose(bank: TrackBank, rows: np.ndarray, speed_sigma: float, *, forget_velocity: bool = True) -> None:
    """Lose ``rows`` (bool mask): keep position and id and, with ``forget_velocity``, forget the velocity (its
    variance back to ``speed_sigma^2``); without, the velocity is kept for the lost tracks' predictor
    (:class:`~motlee_graph.tracking.motion.DecayingVelocity`).

    A track whose tentative re-acquisition was never confirmed goes back to its state before it.
    """
    restore = rows & bank.has_backup & ~bank.confirmed
    bank.states[restore] = bank.backup_states[restore]
    bank.covariances[restore] = bank.backup_covariances[restore]
    bank.bias_sensitivity[restore] = bank.backup_bias_sensitivity[restore]
    bank.bias_sensitivity[rows, :, 2:] = 0.0  # the velocity is forgotten, and with it its error
    bank.has_backup[rows] = False
    bank.confirmed[rows] = False
    bank.hits[rows] = 0  # it must be observed again before it is confirmed again
    if not forget_velocity:
        return
    bank.states[rows, 2:] = 0.0
    covariances = bank.covariances[rows]
    covariances[:, :2, 2:] = 0.0
    covariances[:, 2:, :2] = 0.0
    covariances[:, 2:, 2:] = np.eye(2) * speed_sigma**2
    bank.covariances[rows] = covariances


_ALL_PAIRS = 64
"""Up to this many tracks, :class:`DuplicateMerger` tests every pair instead of querying a k-d tree."""


class DuplicateMerger:
    """Merges pairs of live tracks that stayed on top of each other for ``merge_frames`` frames.

    A pair is close when the positions are within ``merge_distance`` [m] and the squared Mahalanobis distance of
    their difference (covariance :meth:`TrackBank.difference_covariances`) is within the chi-square gate of
    ``merge_gate_probability``. Two tracks this robot measured in the same frame are distinct objects and are
    never merged. The survivor is the established one, else the one with more hits, else the older one; it
    takes the larger hit count. State: ``streaks``, frames in a row each pair of ids has been close.
    """

    def __init__(self, config: TrackerConfig):
        self.config = config
        self.streaks: dict[tuple[str, str], int] = {}

    def merge(self, bank: TrackBank, own_measured: np.ndarray) -> list[tuple[str, str]]:
        """Count this frame's close pairs and merge the ready ones; returns ``(dropped id, survivor id)`` in the
        order merged (a survivor may be dropped by a later pair)."""
        streaks = {key: self.streaks.get(key, 0) + 1 for key in self._close_pairs(bank, own_measured)}
        self.streaks = streaks
        ready = [key for key, count in streaks.items() if count >= self.config.merge_frames]
        if not ready:
            return []
        index = bank.index()
        removed: set[str] = set()
        merged: list[tuple[str, str]] = []
        for id_a, id_b in sorted(ready):
            if id_a in removed or id_b in removed:
                continue
            a, b = index[id_a], index[id_b]
            keep, drop = (a, b) if _survives(bank, a, b) else (b, a)
            removed.add(bank.ids[drop])
            bank.hits[keep] = max(bank.hits[keep], bank.hits[drop])
            merged.append((bank.ids[drop], bank.ids[keep]))
        bank.keep(np.array([track_id not in removed for track_id in bank.ids]))
        self.streaks = {k: v for k, v in streaks.items() if not (set(k) & removed)}
        return merged

    def _close_pairs(self, bank: TrackBank, own_measured: np.ndarray) -> list[tuple[str, str]]:
        """The (sorted) id pairs of live tracks that are close this frame, in row order."""
        cfg = self.config
        if len(bank) < 2:
            return []
        live = ~lost_rows(bank, cfg.coast_frames)
        positions = bank.states[:, :2]
        if len(bank) <= _ALL_PAIRS:
            # few tracks: every pair, in row order, costs less than building a tree; the exact test below keeps
            # the same pairs (the tree's radius has a margin, so it finds every pair that passes the test)
            order = np.arange(len(bank))
            a_rows, b_rows = np.nonzero(order[:, None] < order)  # np.triu_indices(n, 1), at a fraction of its cost
        else:
            # a k-d tree finds the pairs within the distance (n log n), the test is the exact one on them
            found = cKDTree(positions).query_pairs(cfg.merge_distance * (1 + 1e-9), output_type="ndarray")
            found = found[np.lexsort((found[:, 1], found[:, 0]))] if len(found) else found.reshape(0, 2)
            a_rows, b_rows = found[:, 0], found[:, 1]
        d = positions[a_rows] - positions[b_rows]
        close = np.einsum("ni,ni->n", d, d) <= cfg.merge_distance**2
        close &= live[a_rows] & live[b_rows] & ~(own_measured[a_rows] & own_measured[b_rows])
        a_rows, b_rows, d = a_rows[close], b_rows[close], d[close]
        if not len(a_rows):
            return []
        s = bank.difference_covariances(a_rows, b_rows)[:, :2, :2]
        d2 = np.einsum("ni,nij,nj->n", d, solve_2x2_inverse(s), d)
        inside = d2 <= chi2_gate(cfg.merge_gate_probability)
        return [tuple(sorted((bank.ids[a], bank.ids[b]))) for a, b in zip(a_rows[inside], b_rows[inside], strict=True)]


def _survives(bank: TrackBank, a: int, b: int) -> bool:
    key_a = (bool(bank.established[a]), int(bank.hits[a]), -float(bank.created[a]), bank.ids[b])
    key_b = (bool(bank.established[b]), int(bank.hits[b]), -float(bank.created[b]), bank.ids[a])
    return key_a >= key_b
