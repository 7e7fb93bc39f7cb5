"""Candidate pairs for gated association without forming every pair: n log n in what a frame carries.

A pair (a, b) of 2-D points with covariances A and B is inside a chi-square gate ``g`` only if
``d^2 = r^T (A + B)^-1 r <= g``, and since ``d^2 >= |r|^2 / lambda_max(A + B)`` and
``sqrt(lambda_max(A + B)) <= sqrt(lambda_max(A)) + sqrt(lambda_max(B))``, only if
``|r| <= sqrt(g) (sigma_a + sigma_b)``, ``sigma`` the largest standard deviation of a point. So a k-d tree
finds every pair that can pass the gate, and the gate itself is applied exactly, to those pairs only. Points
are bucketed by sigma in powers of two, so that one very uncertain point (a lost track) widens the search of
its own bucket and not everybody's.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["candidate_pairs", "largest_sigma", "nearest_other_distance"]

_BRUTE_FORCE_PAIRS = 4096
"""Up to this many (query, point) pairs :func:`nearest_other_distance` measures them all: building a k-d tree
costs more than that."""


def largest_sigma(covariances: np.ndarray) -> np.ndarray:
    """(n,) the largest standard deviation of each of (n, 2, 2) symmetric covariances (closed form)."""
    a, b, d = covariances[:, 0, 0], 0.5 * (covariances[:, 0, 1] + covariances[:, 1, 0]), covariances[:, 1, 1]
    half_trace = 0.5 * (a + d)
    radius = np.sqrt(np.maximum(0.25 * (a - d) ** 2 + b * b, 0.0))
    return np.sqrt(np.maximum(half_trace + radius, 0.0))


def nearest_other_distance(points: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
    """(m,) the distance [m] from each of (m, 2) ``members`` of the (n, 2) ``points`` (default: all of them) to
    the nearest other point (inf when there is none): the second-nearest neighbour, since the nearest is the
    member itself; in a k-d tree (n log n) but for a few points."""
    queries = points if members is None else members
    if len(points) < 2:
        return np.full(len(queries), np.inf)
    if len(points) * len(queries) <= _BRUTE_FORCE_PAIRS:
        # every distance, the second smallest per query: as the tree's, sqrt(dx^2 + dy^2), to the last bit
        dx = queries[:, None, 0] - points[None, :, 0]
        dy = queries[:, None, 1] - points[None, :, 1]
        return np.sqrt(np.partition(dx * dx + dy * dy, 1, axis=1)[:, 1])
    distances, _ = cKDTree(points).query(queries, k=2)
    return distances[:, 1]


def _buckets(sigma: np.ndarray) -> dict[int, np.ndarray]:
    """Indices grouped by ``ceil(log2(sigma))`` (sigma 0 or tiny in the lowest group)."""
    exponents = np.ceil(np.log2(np.maximum(sigma, 1e-12))).astype(np.int64)
    order = np.argsort(exponents, kind="stable")
    keys, starts = np.unique(exponents[order], return_index=True)
    return dict(zip(keys.tolist(), np.split(order, starts[1:]), strict=True))


def candidate_pairs(
    points_a: np.ndarray, covariances_a: np.ndarray, points_b: np.ndarray, covariances_b: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays ``(ia, ib)``, sorted by ``ia`` then ``ib``, of every pair that can pass the gate ``gate`` on
    ``d^2`` (a superset: apply the gate to these pairs). Points (n, 2) [m], covariances (n, 2, 2) [m^2]."""
    if not len(points_a) or not len(points_b):
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    scale = float(np.sqrt(gate)) * (1.0 + 1e-9)  # the margin keeps pairs on the bound despite rounding
    sigma_a, sigma_b = largest_sigma(covariances_a), largest_sigma(covariances_b)
    found_a, found_b = [], []
    for rows_a in _buckets(sigma_a).values():
        tree_a = cKDTree(points_a[rows_a])
        for rows_b in _buckets(sigma_b).values():
            radius = scale * (sigma_a[rows_a].max() + sigma_b[rows_b].max())
            if not np.isfinite(radius):  # a covariance without bound: every pair is a candidate
                ia, ib = np.meshgrid(rows_a, rows_b, indexing="ij")
                found_a.append(ia.ravel())
                found_b.append(ib.ravel())
                continue
            neighbors = tree_a.query_ball_point(points_b[rows_b], r=radius)
            counts = np.fromiter((len(n) for n in neighbors), dtype=np.int64, count=len(neighbors))
            if counts.sum():
                found_a.append(rows_a[np.concatenate([np.asarray(n, dtype=np.int64) for n in neighbors])])
                found_b.append(np.repeat(rows_b, counts))
    if not found_a:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    ia, ib = np.concatenate(found_a), np.concatenate(found_b)
    order = np.lexsort((ib, ia))
    return ia[order], ib[order]
