"""Track scores from likelihood ratios (Blackman and Popoli, *Design and Analysis of Modern Tracking Systems*,
1999, Sec. 6.2): the sequential log-likelihood ratio of "a target" against "false alarms", with the clutter
density and the detection probability estimated online from this robot's own association statistics.

Score of a track, in the robot's local frame (positions [m], densities [1/m^2]):

* it starts at a detection that explains no track with ``L = ln(beta_NT / beta_FA)``, the prior odds of a
  new target against a false alarm (densities of new targets and of false alarms per frame);
* a lost track re-acquired at a measurement z starts again at ``L = ln(P_D N(z; H x, S) / beta_FA)``, the
  likelihood ratio of its return against a false alarm;
* each later frame adds ``ln(P_D N(z; H x^+, S) / beta_FA)`` when some robot observed it, z the team's
  measurement of the frame (the KCF sums' ``W^-1 w``, covariance R = W^-1; innovation covariance
  ``S = H P^+ H^T + R``), and ``ln(1 - P_D)`` when nobody did;
* the thresholds of Wald's sequential test decide, with alpha = ``score_false_confirm`` (a false track
  confirmed) and beta = ``score_true_drop`` (a true track dropped): confirmed at ``L >= ln((1 - beta) /
  alpha)``, dropped once the score has fallen ``ln((1 - alpha) / beta)`` below its running maximum since the
  track's (re)acquisition, ``L <= max L + ln(beta / (1 - alpha))`` (a CUSUM-style deletion, the usual practice
  for track scores). The fall, not the level, drops a track because the start ``ln(beta_NT / beta_FA)`` is
  itself far below Wald's lower bound wherever new targets are rarer than false alarms (a real detector's
  case): an absolute lower bound would drop every new track on its first frame, so that nothing is ever
  confirmed, no birth is ever counted and the estimated ``beta_NT`` stays at its floor.

So a track started at clutter dies fast where clutter is dense (each hit gains less, the start is lower)
and a well-predicted return is confirmed again at once. :class:`DetectorStatistics` holds the estimates.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import TrackerConfig
from .association import solve_2x2_inverse
from .bank import TrackBank

__all__ = ["DetectorStatistics", "TrackScorer", "log_likelihoods"]

_PRIOR_FRAMES = 20.0  # weight of the priors below, in frames (or tracks) worth of evidence
_PRIOR_DETECTION = 0.9
_PRIOR_CLUTTER = 0.2  # false alarms per frame
_PRIOR_BIRTHS = 0.01  # new targets per frame
_BEARING_BINS = 72  # 5 deg sectors of the sensing region
_MIN_AREA = 10.0  # [m^2]: below any person detector (60 deg out to 5 m is 13 m^2), while few sectors are known
_LOG_2PI = math.log(2.0 * math.pi)


def log_likelihoods(innovations: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """``ln N(nu; 0, S)`` of (n, 2) innovations with (n, 2, 2) covariances S: ``-(d^2 + ln det S) / 2 - ln 2 pi``."""
    d2 = np.einsum("ni,nij,nj->n", innovations, solve_2x2_inverse(covariances), innovations)
    return -0.5 * (d2 + np.log(np.linalg.det(covariances))) - _LOG_2PI


def _bearing_bins(body_points: np.ndarray) -> np.ndarray:
    """(n,) the 5 deg bearing sector of each of (n, 2) points [m] in the body frame."""
    bearings = np.arctan2(body_points[:, 1], body_points[:, 0])
    return np.floor((bearings + math.pi) / (2.0 * math.pi) * _BEARING_BINS).astype(int) % _BEARING_BINS


class DetectorStatistics:
    """Online estimates of this robot's person detector, exponentially forgetting over ``memory`` frames.

    * ``detection_probability`` P_D: the fraction of confirmed, live tracks this robot measured in the
      previous frame that it measures again (a track leaving the field of view counts as a miss);
    * ``clutter_density`` beta_FA [1/m^2]: the detections per frame that explain no established track, over
      the area of the sensing region;
    * ``birth_density`` beta_NT [1/m^2]: new tracks confirmed per frame over the same area;
    * ``area`` [m^2]: the sensing region, the sectors of bearing (5 deg each, body frame) in which a detection
      was ever made, out to the largest range seen: ``sum 1/2 dtheta r_max^2`` (at least 10 m^2, while
      the detections seen so far fill only part of it);
    * ``visible_detection_probability``: the fraction of confirmed, live tracks predicted inside that region
      that this robot measures in a frame, whether or not it measured them the frame before. It is the
      detector's chance per frame of reporting an object in view, which the frame-count rules scale with
      (:func:`~motlee_graph.tracking.management.frame_rules`): a camera that reports what is in view only
      every third frame (MRCLAM) has ``detection_probability`` near its floor, as a track is never measured in
      two frames in a row, and ``visible_detection_probability`` near 1/3.

    Every estimate starts from a prior worth 20 frames (P_D 0.9, 0.2 false alarms and 0.01 new targets per
    frame), so the first frames are not decided by a handful of counts.
    """

    def __init__(self, memory: float):
        self.forget = 1.0 - 1.0 / memory
        self._trials, self._detected = _PRIOR_FRAMES, _PRIOR_FRAMES * _PRIOR_DETECTION
        self._frames, self._clutter = _PRIOR_FRAMES, _PRIOR_FRAMES * _PRIOR_CLUTTER
        self._births = _PRIOR_FRAMES * _PRIOR_BIRTHS
        self._visible_trials, self._visible_detected = _PRIOR_FRAMES, _PRIOR_FRAMES * _PRIOR_DETECTION
        self._sectors = np.zeros(_BEARING_BINS, dtype=bool)
        self._range = 0.0
        self._area = _MIN_AREA  # cached: the properties below are read several times a frame

    def sense(self, body_points: np.ndarray) -> None:
        """Grow the sensing region with this frame's detections (M, 2) in the body frame [m]."""
        if not len(body_points):
            return
        self._sectors[_bearing_bins(body_points)] = True
        self._range = max(self._range, float(np.hypot(body_points[:, 0], body_points[:, 1]).max()))
        sector = 2.0 * math.pi / _BEARING_BINS
        self._area = max(0.5 * sector * np.count_nonzero(self._sectors) * self._range**2, _MIN_AREA)

    def in_view(self, body_points: np.ndarray) -> np.ndarray:
        """(n,) bool: which of the (n, 2) points [m] (body frame) lie inside the sensing region."""
        return self._sectors[_bearing_bins(body_points)] & (
            np.einsum("ni,ni->n", body_points, body_points) <= self._range**2
        )

    def count_visible(self, trials: int, detected: int) -> None:
        """One frame's counts: ``detected`` of the ``trials`` tracks in view measured."""
        f = self.forget
        self._visible_trials = f * self._visible_trials + trials
        self._visible_detected = f * self._visible_detected + detected

    def count(self, trials: int, detected: int, clutter: int) -> None:
        """One frame's counts: ``detected`` of ``trials`` tracks measured again, ``clutter`` detections that
        explain no established track."""
        f = self.forget
        self._trials = f * self._trials + trials
        self._detected = f * self._detected + detected
        self._frames = f * self._frames + 1.0
        self._clutter = f * self._clutter + clutter
        self._births = f * self._births

    def born(self, births: int) -> None:
        """This frame confirmed ``births`` new tracks (after :meth:`count`)."""
        self._births += births

    @property
    def area(self) -> float:
        return self._area

    @property
    def detection_probability(self) -> float:
        return min(max(self._detected / self._trials, 0.05), 0.99)

    @property
    def visible_detection_probability(self) -> float:
        return min(max(self._visible_detected / self._visible_trials, 0.05), 0.99)

    @property
    def clutter_density(self) -> float:
        return max(self._clutter / self._frames, 1e-3) / self._area

    @property
    def birth_density(self) -> float:
        return max(self._births / self._frames, 1e-4) / self._area


class TrackScorer:
    """Keeps the rows' ``scores`` of a :class:`TrackBank` and decides with them (module docstring)."""

    def __init__(self, config: TrackerConfig):
        self.statistics = DetectorStatistics(config.score_memory_frames)
        alpha, beta = config.score_false_confirm, config.score_true_drop
        self.confirm_at = math.log((1.0 - beta) / alpha)
        self.drop_at = math.log(beta / (1.0 - alpha))

    def start_score(self) -> float:
        """``ln(beta_NT / beta_FA)``: the score of a track started at a detection."""
        s = self.statistics
        return math.log(s.birth_density / s.clutter_density)

    def hit_scores(self, log_likelihood: np.ndarray) -> np.ndarray:
        """``ln(P_D N / beta_FA)`` for measurements of log-likelihood ``ln N`` under their tracks."""
        s = self.statistics
        return math.log(s.detection_probability / s.clutter_density) + log_likelihood

    def reidentify_bound(self) -> float:
        """The largest ``d^2 + ln det S`` of a lost track's pairing with a detection that is more likely its
        return than a false alarm or a new target: ``P_D N(z) > beta_FA + beta_NT``."""
        s = self.statistics
        return 2.0 * (math.log(s.detection_probability / (s.clutter_density + s.birth_density)) - _LOG_2PI)

    def sense(self, detections, object_class: str) -> None:
        """This frame's ``detections`` (Detection, body frame) of ``object_class``: the sensing region's area."""
        points = [d.position for d in detections if d.class_name == object_class]
        if points:
            self.statistics.sense(np.array(points))

    def count_association(
        self, bank: TrackBank, lost: np.ndarray, pairs, detections: int, body_positions: np.ndarray
    ) -> None:
        """Count this frame's association ``pairs`` ((detection, track row, stage) triples) of ``detections``
        against the tracks before the frame, whose predicted positions in the body frame are ``body_positions``
        (n, 2) [m]: a confirmed live track this robot measured last frame is a trial of P_D, one predicted in
        view a trial of the visible P_D; a detection that explains no established track counts as clutter."""
        tracks = np.array([track for _, track, _ in pairs], dtype=np.int64)
        live = bank.confirmed & ~lost
        trials = live & bank.own_seen
        detected = int(trials[tracks].sum())
        clutter = detections - int(bank.established[tracks].sum())
        self.statistics.count(int(trials.sum()), detected, clutter)
        visible = live & self.statistics.in_view(body_positions)
        self.statistics.count_visible(int(visible.sum()), int(visible[tracks].sum()))

    def return_score(self, bank: TrackBank, row: int, point: np.ndarray, covariance: np.ndarray) -> float:
        """The score of lost row ``row`` re-acquired at ``point`` (2,) of ``covariance`` (2, 2), before its
        restart: ``ln(P_D N(z; H x^+, S) / beta_FA)``."""
        innovation = (point - bank.states[row, :2])[None]
        total = covariance[None] + bank.total_covariances([row])[:, :2, :2]
        return float(self.hit_scores(log_likelihoods(innovation, total))[0])

    def decisions(self, bank: TrackBank) -> tuple[np.ndarray, np.ndarray]:
        """The (n,) rows the sequential test confirms and drops."""
        return bank.scores >= self.confirm_at, bank.scores <= bank.score_peaks + self.drop_at

    def update(self, bank: TrackBank, frame, rows: np.ndarray) -> None:
        """Add this frame's evidence to the scores of ``rows`` (bool, unconfirmed live tracks not restarted this
        frame), with the prior states of ``bank`` and the frame's KCF sums (a FrameState): an observed row's
        measurement is the team's, ``z = W^-1 w`` with ``R = W^-1``."""
        if not rows.any():
            return
        hit = rows & frame.observed
        if hit.any():
            covariance = solve_2x2_inverse(frame.info_matrices[hit])
            point = np.einsum("nij,nj->ni", covariance, frame.info_vectors[hit])
            innovation = point - bank.states[hit, :2]
            total = covariance + bank.total_covariances(np.flatnonzero(hit))[:, :2, :2]
            bank.scores[hit] += self.hit_scores(log_likelihoods(innovation, total))
        miss = rows & ~frame.observed
        bank.scores[miss] += math.log(1.0 - self.statistics.detection_probability)
        bank.score_peaks[rows] = np.maximum(bank.score_peaks[rows], bank.scores[rows])
