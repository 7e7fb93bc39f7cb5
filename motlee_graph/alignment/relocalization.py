"""Association-free registration of two robots' concurrent detections (global relocalisation).

When the frame alignment is badly wrong, the tracker cannot tell which of robot j's detections belong to
which of robot i's tracks, so correspondences "of the same track" are wrong or missing. Concurrent
detections still carry the alignment: at stamp t, each of i's detections ``a in A_t`` (i's local frame)
corresponds to at most one of j's ``b in B_t`` (j's local frame), with ``b = T_i^j a`` when they are the
same object. This module finds the T that makes the most such pairs agree, by RANSAC:

* a hypothesis comes from two candidate pairs (from one or two stamps) whose distances agree
  (``| |a1 - a2| - |b1 - b2| | <= threshold``), fitted with Arun's method;
* its support is, summed over the stamps, the number of mutual nearest-neighbour pairs between ``T A_t`` and
  ``B_t`` closer than ``threshold``;
* the best hypothesis is refined by a least-squares fit (Arun) to its inliers;
* its **runner-up** is the support of the best hypothesis of the same draws on the pairs that are *not* the
  winner's inliers, refined the same way: how well another alignment explains the window with other pairs,
  i.e. how ambiguous the window is. Two people walking side by side, seen by two robots facing each other, are
  explained about as well by the true alignment as by the one that swaps them (turned by 180 degrees); a
  variant of the winner that explains part of the same pairs does not count.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace

import gtsam
import numpy as np

from ..geometry import transform_points
from .registration import weighted_arun

__all__ = [
    "ConcurrentWindow",
    "Hypothesis",
    "candidate_pairs",
    "concurrent_support",
    "inlier_pairs",
    "ransac_concurrent",
    "refine_on_inliers",
]


Frames = Sequence[tuple[np.ndarray, np.ndarray]]
"""Concurrent detections stamp by stamp: (A_t, B_t) as (n, 2) and (m, 2) arrays."""


@dataclass(frozen=True)
class Hypothesis:
    """A candidate T_i^j with its support (number of agreeing concurrent pairs), their RMS residual [m], and
    the number of stamps at which at least two pairs agree at once (``simultaneous``). One object's nearly
    straight walk can be laid onto another object's walk by many transforms, so pairs of one object over
    time are weak evidence; two objects agreeing at the same stamp fix the transform."""

    transform: gtsam.Pose2
    support: int
    rms: float
    simultaneous: int = 0
    runner_up: Hypothesis | None = None
    """The best hypothesis of the search that found this one on the pairs other than its inliers (see the
    module docstring); None if there were fewer than two such pairs, or no search."""


def inlier_pairs(frames: Frames, transform: gtsam.Pose2, threshold: float):
    """Mutual nearest-neighbour pairs within ``threshold`` at every stamp: (A points, B points) stacked, and
    the number of stamps with at least two such pairs."""
    return _Candidates.from_frames(frames).inliers(transform, threshold)


_RESIDUALS_PER_CHUNK = 200_000


@dataclass(frozen=True)
class _Candidates:
    """Every concurrent pair (a, b) of every stamp, flattened, with the ids of their points and stamps.

    Pairs are in stamp order and, within a stamp, a-major: point i of A_t pairs with all of B_t. Point ids
    index the stamps' points stacked in stamp order; ``n_a`` and ``n_b`` count each stamp's points."""

    n_a: np.ndarray
    n_b: np.ndarray
    a_id: np.ndarray
    b_id: np.ndarray
    stamp_id: np.ndarray
    a: np.ndarray
    b: np.ndarray

    @classmethod
    def from_frames(cls, frames: Frames) -> _Candidates:
        frames = [
            (np.asarray(a, dtype=float).reshape(-1, 2), np.asarray(b, dtype=float).reshape(-1, 2)) for a, b in frames
        ]
        n_a = np.array([len(a) for a, _ in frames], dtype=int)
        n_b = np.array([len(b) for _, b in frames], dtype=int)
        points_a = np.concatenate([a for a, _ in frames]) if frames else np.zeros((0, 2))
        points_b = np.concatenate([b for _, b in frames]) if frames else np.zeros((0, 2))
        stamp_of_a = np.repeat(np.arange(len(frames)), n_a)
        a_id = np.repeat(np.arange(len(points_a)), n_b[stamp_of_a])
        first_b = np.cumsum(n_b) - n_b
        first_pair = np.cumsum(n_b[stamp_of_a]) - n_b[stamp_of_a]
        b_id = first_b[stamp_of_a][a_id] + np.arange(len(a_id)) - first_pair[a_id]
        return cls(n_a, n_b, a_id, b_id, stamp_of_a[a_id], points_a[a_id], points_b[b_id])

    @property
    def stamps(self) -> int:
        return len(self.n_a)

    @property
    def na(self) -> int:
        """Points of A over all stamps."""
        return int(self.n_a.sum())

    @property
    def nb(self) -> int:
        return int(self.n_b.sum())

    @property
    def possible(self) -> int:
        """The most pairs any transform could explain: sum over stamps of min(|A_t|, |B_t|)."""
        return int(np.minimum(self.n_a, self.n_b).sum())

    def without_first(self, count: int) -> _Candidates:
        """The pairs of every stamp but the first ``count`` (the arrays are views or shifted copies)."""
        count = min(count, self.stamps)
        if count == 0:
            return self
        dropped_a, dropped_b = int(self.n_a[:count].sum()), int(self.n_b[:count].sum())
        start = int(np.searchsorted(self.stamp_id, count))
        return _Candidates(
            self.n_a[count:],
            self.n_b[count:],
            self.a_id[start:] - dropped_a,
            self.b_id[start:] - dropped_b,
            self.stamp_id[start:] - count,
            self.a[start:],
            self.b[start:],
        )

    def followed_by(self, later: _Candidates) -> _Candidates:
        """The pairs of these stamps and then of ``later``'s, as if built from both frame lists at once."""
        if later.stamps == 0:
            return self
        if self.stamps == 0:
            return later
        return _Candidates(
            np.concatenate([self.n_a, later.n_a]),
            np.concatenate([self.n_b, later.n_b]),
            np.concatenate([self.a_id, later.a_id + self.na]),
            np.concatenate([self.b_id, later.b_id + self.nb]),
            np.concatenate([self.stamp_id, later.stamp_id + self.stamps]),
            np.concatenate([self.a, later.a]),
            np.concatenate([self.b, later.b]),
        )

    def without_rows(self, rows: np.ndarray) -> _Candidates:
        """These pairs but ``rows`` (the points and stamps, and so ``possible``, stay as they are)."""
        keep = np.ones(len(self.a), dtype=bool)
        keep[rows] = False
        return _Candidates(
            self.n_a, self.n_b, self.a_id[keep], self.b_id[keep], self.stamp_id[keep], self.a[keep], self.b[keep]
        )

    def inliers(self, transform: gtsam.Pose2, threshold: float) -> tuple[np.ndarray, np.ndarray, int]:
        """:func:`inlier_pairs`: the pairs whose points are each other's nearest at their stamp (ties go to
        the lower index) and closer than ``threshold``, in stamp order, and the stamps with two or more."""
        rows = self.inlier_rows(transform, threshold)
        simultaneous = int(np.count_nonzero(np.bincount(self.stamp_id[rows]) >= 2)) if len(rows) else 0
        return self.a[rows], self.b[rows], simultaneous

    def inlier_rows(self, transform: gtsam.Pose2, threshold: float) -> np.ndarray:
        """The rows of :meth:`inliers`' pairs."""
        if not len(self.a):
            return np.zeros(0, dtype=int)
        distance = np.linalg.norm(transform_points(transform, self.a) - self.b, axis=1)
        nearest_of_a = np.zeros(len(self.a), dtype=bool)
        nearest_of_b = np.zeros(len(self.a), dtype=bool)
        # a point's pairs all lie in its stamp, so nearest per point id is nearest within the stamp
        for ids, nearest in ((self.a_id, nearest_of_a), (self.b_id, nearest_of_b)):
            order = np.lexsort((distance, ids))
            first = np.ones(len(order), dtype=bool)
            first[1:] = ids[order[1:]] != ids[order[:-1]]
            nearest[order[first]] = True
        return np.flatnonzero(nearest_of_a & nearest_of_b & (distance <= threshold))

    def support(self, transform: gtsam.Pose2, threshold: float) -> int:
        """Pairs agreeing within ``threshold``, each point counted once (min over the two sides)."""
        if not len(self.a):
            return 0
        offset = transform_points(transform, self.a) - self.b
        close = np.einsum("ni,ni->n", offset, offset) <= threshold**2
        used_a = np.count_nonzero(np.bincount(self.a_id[close], minlength=self.na))
        used_b = np.count_nonzero(np.bincount(self.b_id[close], minlength=self.nb))
        return int(min(used_a, used_b))

    def supports(self, rotations: np.ndarray, translations: np.ndarray, threshold: float) -> np.ndarray:
        """:meth:`support` of many transforms ``R_h a + t_h`` at once, for (H, 2, 2) rotations and (H, 2)
        translations; hypotheses are taken in chunks so the (H, N) residuals stay small."""
        supports = np.zeros(len(rotations), dtype=np.int64)
        chunk = max(1, _RESIDUALS_PER_CHUNK // max(len(self.a), 1))
        na, nb = self.na, self.nb
        for start in range(0, len(rotations), chunk):
            rot, shift = rotations[start : start + chunk], translations[start : start + chunk]
            moved = np.einsum("hij,nj->hni", rot, self.a) + shift[:, None, :]
            offset = moved - self.b[None]
            hyp, pair = np.nonzero(np.einsum("hni,hni->hn", offset, offset) <= threshold**2)
            used_a = np.bincount(np.unique(hyp * na + self.a_id[pair]) // na, minlength=len(rot))
            used_b = np.bincount(np.unique(hyp * nb + self.b_id[pair]) // nb, minlength=len(rot))
            supports[start : start + chunk] = np.minimum(used_a, used_b)
        return supports


def concurrent_support(frames: Frames | _Candidates, transform: gtsam.Pose2, threshold: float) -> Hypothesis:
    """The support of ``transform`` over ``frames`` (each a pair (A_t, B_t) of (n, 2) and (m, 2) arrays, or
    their :func:`candidate_pairs`, which saves building them)."""
    candidates = _pairs_of(frames)
    a, b, simultaneous = candidates.inliers(transform, threshold)
    rms = float(np.sqrt(np.mean(np.sum((transform_points(transform, a) - b) ** 2, axis=1)))) if len(a) else np.inf
    return Hypothesis(transform, len(a), rms, simultaneous)


def candidate_pairs(frames: Frames) -> _Candidates:
    """Every concurrent pair of ``frames``, for :func:`ransac_concurrent` and quick support counts."""
    return _Candidates.from_frames(frames)


def _pairs_of(frames: Frames | _Candidates) -> _Candidates:
    return frames if isinstance(frames, _Candidates) else _Candidates.from_frames(frames)


class ConcurrentWindow:
    """The concurrent detections (A_t, B_t) of the last ``span`` seconds, with their candidate pairs kept up to
    date as frames arrive and expire: each check builds pairs only for the frames that arrived since the
    last one, instead of for the whole window."""

    def __init__(self, span: float):
        self.span = span
        self._frames: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._pairs = _Candidates.from_frames([])
        self._expired = 0  # frames dropped from the front since ``_pairs`` was brought up to date
        self._arrived: list[tuple[np.ndarray, np.ndarray]] = []  # frames added since then

    def __len__(self) -> int:
        return len(self._frames)

    def append(self, stamp: float, a: np.ndarray, b: np.ndarray) -> None:
        """Add the detections of ``stamp`` (not before the newest) and expire those older than ``span``."""
        self._frames.append((stamp, a, b))
        self._arrived.append((a, b))
        while self._frames[0][0] < stamp - self.span:
            self._frames.popleft()
            self._expired += 1

    def own_centre(self) -> np.ndarray:
        """The mean of the first robot's detections in the window (its local frame) [m]; the origin without any."""
        count = sum(len(a) for _, a, _ in self._frames)
        if not count:
            return np.zeros(2)
        return sum(a.sum(axis=0) for _, a, _ in self._frames if len(a)) / count

    @property
    def newest_stamp(self) -> float:
        return self._frames[-1][0]

    def decorrelated_pairs(self) -> _Candidates:
        """:func:`candidate_pairs` of the window with the second robot's detections shifted by half the window's
        frames (cyclically): ``(A_k, B_{(k + n/2) mod n})``. Under any transform, what these pairs support is
        chance (the people have moved on), so the best fit a search finds on them measures how well a wrong
        alignment can explain this window's crowd: more, where more people walk near each other."""
        frames = [(a, b) for _, a, b in self._frames]
        shift = len(frames) // 2
        return _Candidates.from_frames([(a, frames[(k + shift) % len(frames)][1]) for k, (a, _) in enumerate(frames)])

    def pairs(self, after: float = -np.inf) -> _Candidates:
        """:func:`candidate_pairs` of the window's frames with stamps after ``after``."""
        if self._expired or self._arrived:
            built = self._pairs.stamps
            unbuilt = self._arrived[max(0, self._expired - built) :]
            self._pairs = self._pairs.without_first(self._expired).followed_by(_Candidates.from_frames(unbuilt))
            self._expired, self._arrived = 0, []
        if after == -np.inf:
            return self._pairs
        return self._pairs.without_first(sum(1 for stamp, _, _ in self._frames if stamp <= after))


def ransac_concurrent(
    frames: Frames | _Candidates, threshold: float, iterations: int, rng: np.random.Generator
) -> Hypothesis | None:
    """The best-supported T over ``frames`` (as in :func:`concurrent_support`), refined on its inliers; None
    without two candidate pairs."""
    candidates = _pairs_of(frames)
    if len(candidates.a) < 2:
        return None
    first = rng.integers(0, len(candidates.a), size=iterations)
    second = rng.integers(0, len(candidates.a), size=iterations)
    span_a = candidates.a[first] - candidates.a[second]
    span_b = candidates.b[first] - candidates.b[second]
    length_a = np.linalg.norm(span_a, axis=1)
    usable = (length_a >= 2.0 * threshold) & (np.abs(length_a - np.linalg.norm(span_b, axis=1)) <= threshold)
    if not usable.any():
        return None
    first, second, span_a, span_b = first[usable], second[usable], span_a[usable], span_b[usable]
    # the two-pair rigid fit in closed form: R turns a1 - a2 onto b1 - b2, and maps midpoint onto midpoint
    angle = np.arctan2(span_a[:, 0] * span_b[:, 1] - span_a[:, 1] * span_b[:, 0], np.einsum("hi,hi->h", span_a, span_b))
    cos, sin = np.cos(angle), np.sin(angle)
    rotations = np.stack([np.stack([cos, -sin], axis=1), np.stack([sin, cos], axis=1)], axis=1)
    mid_a = 0.5 * (candidates.a[first] + candidates.a[second])
    mid_b = 0.5 * (candidates.b[first] + candidates.b[second])
    translations = mid_b - np.einsum("hij,hj->hi", rotations, mid_a)
    supports = candidates.supports(rotations, translations, threshold)
    best = int(np.argmax(supports))  # the first of the best
    i, j = first[best], second[best]
    transform = weighted_arun(candidates.a[[i, j]], candidates.b[[i, j]])
    winner = refine_on_inliers(candidates, transform, threshold)
    return replace(winner, runner_up=_runner_up(candidates, winner, rotations, angle, translations, threshold))


def _runner_up(
    candidates: _Candidates,
    winner: Hypothesis,
    rotations: np.ndarray,
    angles: np.ndarray,
    translations: np.ndarray,
    threshold: float,
) -> Hypothesis | None:
    """On the pairs other than ``winner``'s inliers, the best of the hypotheses ((H, 2, 2) rotations by angles
    (H,) [rad], translations (H, 2) [m]) there, refined on its inliers; None with fewer than two such pairs."""
    rest = candidates.without_rows(candidates.inlier_rows(winner.transform, threshold))
    if len(rest.a) < 2:
        return None
    best = int(np.argmax(rest.supports(rotations, translations, threshold)))
    pose = gtsam.Pose2(translations[best, 0], translations[best, 1], angles[best])
    return refine_on_inliers(rest, pose, threshold)


def refine_on_inliers(frames: Frames | _Candidates, transform: gtsam.Pose2, threshold: float) -> Hypothesis:
    """The least-squares (Arun) fit to ``transform``'s inlier pairs if it explains at least as many pairs,
    else ``transform`` itself, with its support over ``frames`` (as in :func:`concurrent_support`)."""
    candidates = _pairs_of(frames)
    a, b, _ = candidates.inliers(transform, threshold)
    if len(a) >= 2:
        refined = concurrent_support(candidates, weighted_arun(a, b), threshold)
        if refined.support >= len(a):
            return refined
    return concurrent_support(candidates, transform, threshold)
