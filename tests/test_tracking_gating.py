"""Gated association without every pair: the k-d tree candidates contain every pair inside the gate, and the
grouped assignment equals the dense one."""

from __future__ import annotations

import numpy as np
import pytest

from motlee_graph.tracking import association
from motlee_graph.tracking.association import _assign_by_groups, _assign_dense, assign_gated, chi2_gate
from motlee_graph.tracking.gating import candidate_pairs, largest_sigma


def random_covariances(rng, n, scales):
    roots = rng.normal(size=(n, 2, 2)) * np.asarray(scales)[:, None, None]
    return roots @ np.swapaxes(roots, 1, 2) + 1e-6 * np.eye(2)


def test_largest_sigma_is_the_root_of_the_largest_eigenvalue():
    rng = np.random.default_rng(0)
    covariances = random_covariances(rng, 50, rng.uniform(0.01, 5, 50))
    np.testing.assert_allclose(largest_sigma(covariances), np.sqrt(np.linalg.eigvalsh(covariances)[:, -1]), rtol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_candidates_hold_every_pair_inside_the_gate(seed):
    rng = np.random.default_rng(seed)
    m, n = 300, 250
    a, b = rng.uniform(0, 30, (m, 2)), rng.uniform(0, 30, (n, 2))
    cov_a = random_covariances(rng, m, rng.uniform(0.02, 0.3, m))
    cov_b = random_covariances(rng, n, np.where(rng.random(n) < 0.05, 4.0, rng.uniform(0.05, 0.5, n)))
    gate = chi2_gate(0.999)
    d2 = association.mahalanobis_squared(a, cov_a, b, cov_b)
    inside = set(zip(*np.nonzero(d2 <= gate), strict=True))
    ia, ib = candidate_pairs(a, cov_a, b, cov_b, gate)
    found = set(zip(ia.tolist(), ib.tolist(), strict=True))
    assert inside and inside <= found
    assert len(found) < 0.25 * m * n  # far fewer than every pair


@pytest.mark.parametrize(("seed", "m", "n"), [(0, 1, 1), (1, 1, 300), (2, 40, 30), (3, 150, 140), (4, 2, 1)])
def test_bounded_distances_equal_every_pair_distances_inside_the_gate(seed, m, n):
    """The pairs the bound keeps have the dense d^2 to the last bit, every pair inside the gate is kept (with
    huge, near-singular and NaN covariances), and the assignment is the same."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 20, (m, 2))
    b = np.vstack([a[: n // 2] + rng.normal(scale=0.3, size=(min(m, n // 2), 2)), rng.uniform(0, 20, (n, 2))])[:n]
    cov_a = random_covariances(rng, m, rng.uniform(0.02, 0.5, m))
    cov_b = random_covariances(rng, n, np.where(rng.random(n) < 0.05, 30.0, rng.uniform(0.05, 0.5, n)))
    cov_b[rng.random(n) < 0.05] = np.diag([1e-12, 4.0])
    if n > 2:
        cov_b[1] = np.nan
    gate = chi2_gate(0.999)
    dense = association.mahalanobis_squared(a, cov_a, b, cov_b)
    rows, cols, d2 = association.gated_mahalanobis_squared(a, cov_a, b, cov_b, gate)
    assert (np.lexsort((cols, rows)) == np.arange(len(rows))).all()
    np.testing.assert_array_equal(d2, dense[rows, cols])  # NaN where NaN
    kept = np.zeros(dense.shape, dtype=bool)
    kept[rows, cols] = True
    assert kept[~(dense > gate)].all()
    bounded = np.full(dense.shape, np.inf)
    bounded[rows, cols] = d2
    assert association.gnn_assign_pairs(rows, cols, d2, gate) == association.gnn_assign(dense, gate)
    assert association.gnn_assign(bounded, gate) == association.gnn_assign(dense, gate)


@pytest.mark.parametrize(("seed", "by_likelihood"), [(0, False), (1, True), (2, True), (3, False)])
def test_grouped_assignment_equals_the_dense_one(seed, by_likelihood):
    rng = np.random.default_rng(seed)
    n = 400
    truth = rng.uniform(0, 40, (n, 2))
    tracks = truth + rng.normal(scale=0.2, size=(n, 2))
    measured = rng.random(n) < 0.8
    measurements = np.vstack(
        [truth[measured] + rng.normal(scale=0.1, size=(measured.sum(), 2)), rng.uniform(0, 40, (30, 2))]
    )
    meas_cov = random_covariances(rng, len(measurements), np.full(len(measurements), 0.1))
    track_cov = random_covariances(rng, n, rng.uniform(0.1, 1.0, n))
    gate = chi2_gate(0.999)
    dense = _assign_dense(measurements, meas_cov, tracks, track_cov, gate, by_likelihood)
    grouped = _assign_by_groups(measurements, meas_cov, tracks, track_cov, gate, by_likelihood)
    assert len(dense) > 200 and grouped == sorted(dense)


def test_ten_thousand_detections_associate_without_every_pair(monkeypatch):
    """10,000 x 10,000 pairs as a dense problem would be 3.2 GB of innovation covariances alone."""
    rng = np.random.default_rng(7)
    n = 10_000
    tracks = rng.uniform(0, 300, (n, 2))
    measurements = tracks + rng.normal(scale=0.05, size=(n, 2))
    cov = np.broadcast_to(np.eye(2) * 0.01, (n, 2, 2)).copy()

    dense = association.mahalanobis_squared
    largest = []

    def refuse_dense(measurements, measurement_covariances, positions, covariances):
        largest.append(len(measurements) * len(positions))
        assert largest[-1] <= association.DENSE_PAIRS, "a 10,000 x 10,000 problem must not be solved densely"
        return dense(measurements, measurement_covariances, positions, covariances)

    monkeypatch.setattr(association, "mahalanobis_squared", refuse_dense)
    pairs = assign_gated(measurements, cov, tracks, cov, chi2_gate(0.999))
    assert len(pairs) > 0.95 * n
    assert sum(m == t for m, t in pairs) > 0.95 * n
    assert max(largest) < 100  # the groups are a few detections each
