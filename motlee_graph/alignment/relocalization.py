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
* the best hypothesis is refined by a least-squares fit (Arun) to its inliers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from ..geometry import transform_points
from .registration import weighted_arun

__all__ = [
    "Hypothesis",
    "candidate_pairs",
    "concurrent_support",
    "frame_block",
    "inlier_pairs",
    "ransac_concurrent",
    "refine_on_inliers",
]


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


def inlier_pairs(frames: Sequence[tuple[np.ndarray, np.ndarray]], transform: gtsam.Pose2, threshold: float):
    """Mutual nearest-neighbour pairs within ``threshold`` at every stamp: (A points, B points) stacked, and
    the number of stamps with at least two such pairs."""
    return _Candidates(frames).inliers(transform, threshold)


_RESIDUALS_PER_CHUNK = 200_000


class _Candidates:
    """Every concurrent pair (a, b) of every stamp, flattened, with the ids of their points and stamps."""

    def __init__(self, frames: Sequence[tuple[np.ndarray, np.ndarray]], blocks: Sequence[tuple] | None = None):
        blocks = list(blocks) if blocks is not None else [frame_block(a, b) for a, b in frames]
        if not blocks:
            self.a, self.b = np.zeros((0, 2)), np.zeros((0, 2))
            self.a_id = self.b_id = self.stamp_id = np.zeros(0, dtype=int)
            self.na = self.nb = self.possible = 0
            return
        a, b, a_local, b_local, n_a, n_b = zip(*blocks, strict=True)
        n_a, n_b = np.array(n_a), np.array(n_b)
        sizes = n_a * n_b
        self.stamp_id = np.repeat(np.arange(len(blocks)), sizes)
        self.a, self.b = np.concatenate(a), np.concatenate(b)
        # point ids run on over the stamps: a stamp's local ids are offset by the points of those before it
        self.a_id = np.concatenate(a_local) + np.repeat(np.cumsum(n_a) - n_a, sizes)
        self.b_id = np.concatenate(b_local) + np.repeat(np.cumsum(n_b) - n_b, sizes)
        self.na, self.nb = int(n_a.sum()), int(n_b.sum())
        self.possible = int(np.minimum(n_a, n_b).sum())
        """The most pairs any transform could explain: sum over stamps of min(|A_t|, |B_t|)."""

    def inliers(self, transform: gtsam.Pose2, threshold: float) -> tuple[np.ndarray, np.ndarray, int]:
        """:func:`inlier_pairs`: the pairs whose points are each other's nearest at their stamp (ties go to
        the lower index) and closer than ``threshold``, in stamp order, and the stamps with two or more."""
        if not len(self.a):
            return np.zeros((0, 2)), np.zeros((0, 2)), 0
        distance = np.linalg.norm(transform_points(transform, self.a) - self.b, axis=1)
        nearest_of_a = np.zeros(len(self.a), dtype=bool)
        nearest_of_b = np.zeros(len(self.a), dtype=bool)
        # a point's pairs all lie in its stamp, so nearest per point id is nearest within the stamp
        for ids, nearest in ((self.a_id, nearest_of_a), (self.b_id, nearest_of_b)):
            order = np.lexsort((distance, ids))
            first = np.ones(len(order), dtype=bool)
            first[1:] = ids[order[1:]] != ids[order[:-1]]
            nearest[order[first]] = True
        rows = np.flatnonzero(nearest_of_a & nearest_of_b & (distance <= threshold))
        simultaneous = int(np.count_nonzero(np.bincount(self.stamp_id[rows]) >= 2)) if len(rows) else 0
        return self.a[rows], self.b[rows], simultaneous

    def support(self, transform: gtsam.Pose2, threshold: float) -> int:
        """Pairs agreeing within ``threshold``, each point counted once (min over the two sides)."""
        residual = np.linalg.norm(transform_points(transform, self.a) - self.b, axis=1)
        inlier = residual <= threshold
        used_a = np.count_nonzero(np.bincount(self.a_id[inlier], minlength=self.na))
        used_b = np.count_nonzero(np.bincount(self.b_id[inlier], minlength=self.nb))
        return int(min(used_a, used_b))

    def supports(self, rotations: np.ndarray, translations: np.ndarray, threshold: float) -> np.ndarray:
        """:meth:`support` of many transforms at once, ``R_h a + t_h`` for (H, 2, 2) rotations and (H, 2)
        translations; hypotheses are taken in chunks so the (H, N) residuals stay small."""
        supports = np.zeros(len(rotations), dtype=np.int64)
        chunk = max(1, _RESIDUALS_PER_CHUNK // max(len(self.a), 1))
        for start in range(0, len(rotations), chunk):
            rot, shift = rotations[start : start + chunk], translations[start : start + chunk]
            moved = np.einsum("hij,nj->hni", rot, self.a) + shift[:, None, :]
            offset = moved - self.b[None]
            hyp, pair = np.nonzero(np.einsum("hni,hni->hn", offset, offset) <= threshold**2)
            used_a = np.bincount(np.unique(hyp * self.na + self.a_id[pair]) // self.na, minlength=len(rot))
            used_b = np.bincount(np.unique(hyp * self.nb + self.b_id[pair]) // self.nb, minlength=len(rot))
            supports[start : start + chunk] = np.minimum(used_a, used_b)
        return supports


def concurrent_support(
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    transform: gtsam.Pose2,
    threshold: float,
    candidates: _Candidates | None = None,
) -> Hypothesis:
    """The support of ``transform`` over ``frames`` (each a pair (A_t, B_t) of (n, 2) and (m, 2) arrays);
    ``candidates``, if given, must be :func:`candidate_pairs` of the same frames (it saves building them)."""
    candidates = candidates if candidates is not None else _Candidates(frames)
    a, b, simultaneous = candidates.inliers(transform, threshold)
    rms = float(np.sqrt(np.mean(np.sum((transform_points(transform, a) - b) ** 2, axis=1)))) if len(a) else np.inf
    return Hypothesis(transform, len(a), rms, simultaneous)


def frame_block(a: np.ndarray, b: np.ndarray) -> tuple:
    """The candidate pairs of one stamp: (A repeated, B tiled, A ids, B ids, len A, len B)."""
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    n_a, n_b = len(a), len(b)
    pair = np.arange(n_a * n_b)
    a_local, b_local = pair // max(n_b, 1), pair % max(n_b, 1)
    return a[a_local], b[b_local], a_local, b_local, n_a, n_b


def candidate_pairs(
    frames: Sequence[tuple[np.ndarray, np.ndarray]], blocks: Sequence[tuple] | None = None
) -> _Candidates:
    """Every concurrent pair of ``frames`` (from precomputed :func:`frame_block` s if given), for
    :func:`ransac_concurrent` and quick support counts."""
    return _Candidates(frames, blocks)


def ransac_concurrent(
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    candidates: _Candidates | None = None,
) -> Hypothesis | None:
    """The best-supported T over ``frames``, refined on its inliers; None without two candidate pairs."""
    candidates = candidates if candidates is not None else _Candidates(frames)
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
    best = int(np.argmax(candidates.supports(rotations, translations, threshold)))  # the first of the best
    i, j = first[best], second[best]
    transform = weighted_arun(candidates.a[[i, j]], candidates.b[[i, j]])
    return refine_on_inliers(frames, transform, threshold, candidates)


def refine_on_inliers(
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    transform: gtsam.Pose2,
    threshold: float,
    candidates: _Candidates | None = None,
) -> Hypothesis:
    """The least-squares (Arun) fit to ``transform``'s inlier pairs if it explains at least as many pairs,
    else ``transform`` itself, with its support over ``frames`` (``candidates`` as in
    :func:`concurrent_support`)."""
    candidates = candidates if candidates is not None else _Candidates(frames)
    a, b, _ = candidates.inliers(transform, threshold)
    if len(a) >= 2:
        refined = concurrent_support(frames, weighted_arun(a, b), threshold, candidates)
        if refined.support >= len(a):
            return refined
    return concurrent_support(frames, transform, threshold, candidates)
