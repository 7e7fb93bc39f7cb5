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

    def __init__(self, frames: Sequence[tuple[np.ndarray, np.ndarray]]):
        frames = [
            (np.asarray(a, dtype=float).reshape(-1, 2), np.asarray(b, dtype=float).reshape(-1, 2)) for a, b in frames
        ]
        n_a = np.array([len(a) for a, _ in frames], dtype=int)
        n_b = np.array([len(b) for _, b in frames], dtype=int)
        points_a = np.concatenate([a for a, _ in frames]) if frames else np.zeros((0, 2))
        points_b = np.concatenate([b for _, b in frames]) if frames else np.zeros((0, 2))
        # every (a, b) of one stamp, stamp by stamp, a-major: point i of A_t pairs with all of B_t
        stamp_of_a = np.repeat(np.arange(len(frames)), n_a)
        self.a_id = np.repeat(np.arange(len(points_a)), n_b[stamp_of_a])
        first_b = np.cumsum(n_b) - n_b
        first_pair = np.cumsum(n_b[stamp_of_a]) - n_b[stamp_of_a]
        self.b_id = first_b[stamp_of_a][self.a_id] + np.arange(len(self.a_id)) - first_pair[self.a_id]
        self.stamp_id = stamp_of_a[self.a_id]
        self.a, self.b = points_a[self.a_id], points_b[self.b_id]
        self.na, self.nb = len(points_a), len(points_b)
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
        rotation = np.array(transform.rotation().matrix())[None]
        return int(self.supports(rotation, np.array([[transform.x(), transform.y()]]), threshold)[0])

    def supports(self, rotations: np.ndarray, translations: np.ndarray, threshold: float) -> np.ndarray:
        """:meth:`support` of many transforms ``R_h a + t_h`` at once, for (H, 2, 2) rotations and (H, 2)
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


def candidate_pairs(frames: Sequence[tuple[np.ndarray, np.ndarray]]) -> _Candidates:
    """Every concurrent pair of ``frames``, for :func:`ransac_concurrent` and quick support counts."""
    return _Candidates(frames)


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
