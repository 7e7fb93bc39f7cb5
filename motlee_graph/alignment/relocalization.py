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
    sources, targets = [], []
    simultaneous = 0
    for a, b in frames:
        if not len(a) or not len(b):
            continue
        moved = transform_points(transform, a)
        d = np.linalg.norm(moved[:, None, :] - b[None, :, :], axis=2)
        best_b = d.argmin(axis=1)
        best_a = d.argmin(axis=0)
        rows = np.flatnonzero((best_a[best_b] == np.arange(len(a))) & (d[np.arange(len(a)), best_b] <= threshold))
        if len(rows):
            sources.append(a[rows])
            targets.append(b[best_b[rows]])
            simultaneous += len(rows) >= 2
    if not sources:
        return np.zeros((0, 2)), np.zeros((0, 2)), 0
    return np.vstack(sources), np.vstack(targets), simultaneous


class _Candidates:
    """Every concurrent pair (a, b) of every stamp, flattened, with the ids of their points."""

    def __init__(self, frames: Sequence[tuple[np.ndarray, np.ndarray]], blocks: Sequence[tuple] | None = None):
        blocks = list(blocks) if blocks is not None else [frame_block(a, b) for a, b in frames]
        blocks = [blk for blk in blocks if len(blk[0])]
        na = nb = 0
        a_ids, b_ids = [], []
        for _, _, a_local, b_local, n_a, n_b in blocks:
            a_ids.append(a_local + na)
            b_ids.append(b_local + nb)
            na += n_a
            nb += n_b
        self.a = np.vstack([blk[0] for blk in blocks]) if blocks else np.zeros((0, 2))
        self.b = np.vstack([blk[1] for blk in blocks]) if blocks else np.zeros((0, 2))
        self.a_id = np.concatenate(a_ids) if blocks else np.zeros(0, dtype=int)
        self.b_id = np.concatenate(b_ids) if blocks else np.zeros(0, dtype=int)
        self.na, self.nb = na, nb

    def support(self, transform: gtsam.Pose2, threshold: float) -> int:
        """Pairs agreeing within ``threshold``, each point counted once (min over the two sides)."""
        residual = np.linalg.norm(transform_points(transform, self.a) - self.b, axis=1)
        inlier = residual <= threshold
        used_a = np.count_nonzero(np.bincount(self.a_id[inlier], minlength=self.na))
        used_b = np.count_nonzero(np.bincount(self.b_id[inlier], minlength=self.nb))
        return int(min(used_a, used_b))


def concurrent_support(
    frames: Sequence[tuple[np.ndarray, np.ndarray]], transform: gtsam.Pose2, threshold: float
) -> Hypothesis:
    """The support of ``transform`` over ``frames`` (each a pair (A_t, B_t) of (n, 2) and (m, 2) arrays)."""
    a, b, simultaneous = inlier_pairs(frames, transform, threshold)
    rms = float(np.sqrt(np.mean(np.sum((transform_points(transform, a) - b) ** 2, axis=1)))) if len(a) else np.inf
    return Hypothesis(transform, len(a), rms, simultaneous)


def frame_block(a: np.ndarray, b: np.ndarray) -> tuple:
    """The candidate pairs of one stamp: (A repeated, B tiled, A ids, B ids, len A, len B)."""
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    return (
        np.repeat(a, len(b), axis=0),
        np.tile(b, (len(a), 1)),
        np.repeat(np.arange(len(a)), len(b)),
        np.tile(np.arange(len(b)), len(a)),
        len(a),
        len(b),
    )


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
    best_transform, best_support = None, -1
    for i, j in zip(first, second, strict=True):
        a1, a2, b1, b2 = candidates.a[i], candidates.a[j], candidates.b[i], candidates.b[j]
        span_a = np.linalg.norm(a1 - a2)
        if span_a < 2.0 * threshold or abs(span_a - np.linalg.norm(b1 - b2)) > threshold:
            continue
        transform = weighted_arun(np.array([a1, a2]), np.array([b1, b2]))
        support = candidates.support(transform, threshold)
        if support > best_support:
            best_transform, best_support = transform, support
    if best_transform is None:
        return None
    return refine_on_inliers(frames, best_transform, threshold)


def refine_on_inliers(
    frames: Sequence[tuple[np.ndarray, np.ndarray]], transform: gtsam.Pose2, threshold: float
) -> Hypothesis:
    """The least-squares (Arun) fit to ``transform``'s inlier pairs if it explains at least as many pairs,
    else ``transform`` itself, with its support over ``frames``."""
    a, b, _ = inlier_pairs(frames, transform, threshold)
    if len(a) >= 2:
        refined = concurrent_support(frames, weighted_arun(a, b), threshold)
        if refined.support >= len(a):
            return refined
    return concurrent_support(frames, transform, threshold)
