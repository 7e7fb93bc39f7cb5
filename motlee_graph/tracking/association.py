"""Global-nearest-neighbour data association with Mahalanobis gating.

The cost of pairing measurement m with track t is the squared Mahalanobis distance of the innovation,
``d^2 = (z_m - H x_t^+)^T S^-1 (z_m - H x_t^+)`` with ``S = H P_t^+ H^T + R~_m`` (paper, Sec. III-D).
Under a correct pairing ``d^2 ~ chi^2(2)``, so the gate is a chi-square quantile: a pair is admissible when
``d^2 <= chi2.ppf(p_gate, 2) * gate_scale``. Gating on ``d^2`` (not on the negative log-likelihood, which
adds ``log det S``) keeps the gate *wider* for more uncertain tracks and measurements, as it must be.
The assignment minimises the total cost over admissible pairs (scipy's ``linear_sum_assignment``).
:func:`assign_cascade` runs it stage by stage, each stage's tracks getting what earlier stages left.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.stats import chi2

from .gating import candidate_pairs, largest_sigma

__all__ = [
    "assign_cascade",
    "assign_gated",
    "chi2_gate",
    "gated_mahalanobis_squared",
    "gnn_assign",
    "gnn_assign_pairs",
    "likelihood_costs",
    "mahalanobis_squared",
    "solve_2x2_inverse",
]

_BLOCKED = 1e12
DENSE_PAIRS = 1 << 16
"""Up to this many measurement-track pairs an association is one dense problem (every bundled log)."""
_ANY_FINITE = float(np.finfo(float).max)  # a gate that admits every finite cost
BOUNDED_PAIRS = 256
"""From this many pairs a dense d^2 association evaluates the quadratic form only where a cheap bound lets a
pair pass the gate (:func:`gated_mahalanobis_squared`); below, on every pair (the bound costs more than it saves)."""
_BOUND_MARGIN = 1.0 + 1e-6  # widens the bound's gate: no pair that the exact d^2 admits is lost to rounding


@cache
def chi2_gate(probability: float, dof: int = 2) -> float:
    """``chi2.ppf(probability, dof)``: the squared-Mahalanobis gate."""
    return float(chi2.ppf(probability, dof))


def solve_2x2_inverse(matrices: np.ndarray) -> np.ndarray:
    """Closed-form inverse of a stack (..., 2, 2) of symmetric positive-definite matrices."""
    a = matrices[..., 0, 0]
    b = matrices[..., 0, 1]
    c = matrices[..., 1, 0]
    d = matrices[..., 1, 1]
    det = a * d - b * c
    inv = np.empty_like(matrices)
    inv[..., 0, 0] = d / det
    inv[..., 0, 1] = -b / det
    inv[..., 1, 0] = -c / det
    inv[..., 1, 1] = a / det
    return inv


def mahalanobis_squared(
    measurements: np.ndarray,
    measurement_covariances: np.ndarray,
    predicted_positions: np.ndarray,
    predicted_covariances: np.ndarray,
) -> np.ndarray:
    """(M, N) squared Mahalanobis distances between M measurements and N predicted positions.

    ``S_mn = R_m + P_n`` with ``R_m`` (M, 2, 2) and ``P_n = H P^+ H^T`` (N, 2, 2).
    """
    innovation = measurements[:, None, :] - predicted_positions[None, :, :]
    s_inv = solve_2x2_inverse(measurement_covariances[:, None] + predicted_covariances[None, :])
    return np.einsum("mni,mnij,mnj->mn", innovation, s_inv, innovation)


def gated_mahalanobis_squared(
    measurements: np.ndarray,
    measurement_covariances: np.ndarray,
    predicted_positions: np.ndarray,
    predicted_covariances: np.ndarray,
    gate: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rows, cols, d2)``: the pairs (measurement, position), in row-major order, whose ``d^2`` can be within
    ``gate``, with :func:`mahalanobis_squared`'s values for them; every pair that it puts inside the gate is one.

    ``d^2 = r^T S^-1 r >= |r|^2 / lambda_max(S)`` and ``sqrt(lambda_max(R + P)) <= sigma_R + sigma_P`` (the
    largest standard deviations, :mod:`.gating`), so a pair with ``|r|^2 > gate (sigma_R + sigma_P)^2`` is
    outside the gate: that bound costs a few operations per pair, and the quadratic form (a 2x2 inverse and a
    three-operand product) is evaluated on the other pairs only, with the same arithmetic per pair as
    :func:`mahalanobis_squared`, so the values are equal to the last bit.
    """
    m, n = len(measurements), len(predicted_positions)
    dx = measurements[:, None, 0] - predicted_positions[None, :, 0]
    dy = measurements[:, None, 1] - predicted_positions[None, :, 1]
    reach = largest_sigma(measurement_covariances)[:, None] + largest_sigma(predicted_covariances)[None, :]
    # written to fail (keep the pair) on NaN: a covariance without bound leaves every pair a candidate
    rows, cols = np.nonzero(~(dx * dx + dy * dy > (gate * _BOUND_MARGIN) * (reach * reach)))
    if not len(rows):
        return rows, cols, np.zeros(0)
    # einsum reduces a stack of one matrix in another order than a longer stack (the last bit can differ): a lone
    # pair of a larger matrix is evaluated twice, as mahalanobis_squared evaluates it among the others
    lone = len(rows) == 1 and m * n > 1
    pick = (np.repeat(rows, 2), np.repeat(cols, 2)) if lone else (rows, cols)
    innovation = measurements[pick[0]] - predicted_positions[pick[1]]
    s_inv = solve_2x2_inverse(measurement_covariances[pick[0]] + predicted_covariances[pick[1]])
    return rows, cols, np.einsum("ni,nij,nj->n", innovation, s_inv, innovation)[: len(rows)]


def likelihood_costs(
    squared_distances: np.ndarray, innovation_covariances: np.ndarray, gate: float, bound: float | None = None
) -> np.ndarray:
    """Assignment costs ``d^2 + ln det S`` for pairs inside the gate ``d^2 <= gate``, inf outside.

    ``d^2 + ln det S`` is twice the negative log-likelihood of a Gaussian innovation with covariance S, up to
    a constant; it is shifted so that the smallest cost is 0. ``squared_distances`` (M, N) and
    ``innovation_covariances`` (M, N, 2, 2). ``bound``: pairs with ``d^2 + ln det S > bound`` (before the
    shift) are inadmissible too (a likelihood-ratio test, e.g. :meth:`.scoring.TrackScorer.reidentify_bound`).
    """
    log_det = np.log(np.linalg.det(innovation_covariances))
    cost = squared_distances + log_det
    inside = squared_distances <= gate
    if bound is not None:
        inside &= cost <= bound
    return np.where(inside, cost - log_det.min(), np.inf)


def gnn_assign(costs: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """Optimal one-to-one assignment of rows to columns among pairs with ``cost <= gate``.

    Returns (row, column) pairs; rows and columns left out are unassigned.
    """
    if costs.size == 0:
        return []
    admissible = costs <= gate
    if not admissible.any():
        return []
    per_row, per_col = admissible.sum(axis=1), admissible.sum(axis=0)
    if per_row.max() == 1 and per_col.max() == 1 and costs[admissible].max() < _BLOCKED:
        # No row or column has a choice (the usual frame): every admissible pair is in the optimum, which is
        # unique (any other one takes at least two blocked pairs), and in row order as the solver returns it.
        return [(int(i), int(j)) for i, j in zip(*np.nonzero(admissible), strict=True)]
    # Only rows/columns with an admissible pair take part; blocked pairs get a huge cost.
    rows = np.flatnonzero(per_row)
    cols = np.flatnonzero(per_col)
    sub = np.where(admissible[rows][:, cols], costs[rows][:, cols], _BLOCKED)
    r, c = linear_sum_assignment(sub)
    keep = sub[r, c] < _BLOCKED
    return [(int(rows[i]), int(cols[j])) for i, j in zip(r[keep], c[keep], strict=True)]


def gnn_assign_pairs(rows: np.ndarray, cols: np.ndarray, costs: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """:func:`gnn_assign` of a sparse cost matrix, the same pairs: ``costs`` (K,) of the pairs ``(rows, cols)``, in
    row-major order, each at most once; the pairs not given are inadmissible. For large, sparse problems (the
    dense form's few operations per pair cost less on a small matrix than this one's sorting)."""
    admissible = costs <= gate
    if not admissible.all():
        rows, cols, costs = rows[admissible], cols[admissible], costs[admissible]
    if not len(rows):
        return []
    unique_rows, row_of = np.unique(rows, return_inverse=True)
    unique_cols, col_of = np.unique(cols, return_inverse=True)
    if len(unique_rows) == len(rows) == len(unique_cols) and costs.max() < _BLOCKED:
        # No row or column has a choice (the usual frame): every admissible pair is in the optimum, which is
        # unique (any other one takes at least two blocked pairs), and in row order as the solver returns it.
        return list(zip(rows.tolist(), cols.tolist(), strict=True))
    # Only rows/columns with an admissible pair take part; blocked pairs get a huge cost.
    sub = np.full((len(unique_rows), len(unique_cols)), _BLOCKED)
    sub[row_of, col_of] = costs
    r, c = linear_sum_assignment(sub)
    keep = sub[r, c] < _BLOCKED
    return list(zip(unique_rows[r[keep]].tolist(), unique_cols[c[keep]].tolist(), strict=True))


def assign_gated(
    measurements: np.ndarray,
    measurement_covariances: np.ndarray,
    predicted_positions: np.ndarray,
    predicted_covariances: np.ndarray,
    gate: float,
    *,
    by_likelihood: bool = False,
    bound: float | None = None,
) -> list[tuple[int, int]]:
    """GNN pairs (measurement, track) with ``d^2 <= gate``, minimising the total d^2, or with ``by_likelihood``
    the total ``d^2 + ln det S`` (:func:`likelihood_costs`, with its ``bound``). Arguments as in
    :func:`mahalanobis_squared`.

    Up to :data:`DENSE_PAIRS` pairs it is one dense problem. Beyond, the pairs that can pass the gate come
    from a k-d tree (:func:`~motlee_graph.tracking.gating.candidate_pairs`) and each connected group of them is
    its own problem: the optimum is the same (groups share nothing), in memory and time near-linear in the
    measurements and tracks while the groups stay small."""
    if len(measurements) * len(predicted_positions) > DENSE_PAIRS:
        return _assign_by_groups(
            measurements,
            measurement_covariances,
            predicted_positions,
            predicted_covariances,
            gate,
            by_likelihood,
            bound,
        )
    return _assign_dense(
        measurements, measurement_covariances, predicted_positions, predicted_covariances, gate, by_likelihood, bound
    )


def _assign_dense(
    measurements, measurement_covariances, predicted_positions, predicted_covariances, gate, by_likelihood, bound=None
):
    if not by_likelihood and len(measurements) * len(predicted_positions) >= BOUNDED_PAIRS:
        # only the pairs inside the gate matter to gnn_assign; the likelihood costs' shift needs every pair's S
        pairs = gated_mahalanobis_squared(
            measurements, measurement_covariances, predicted_positions, predicted_covariances, gate
        )
        return gnn_assign_pairs(*pairs, gate)
    costs = mahalanobis_squared(measurements, measurement_covariances, predicted_positions, predicted_covariances)
    if by_likelihood:
        innovation = measurement_covariances[:, None] + predicted_covariances[None]
        costs = likelihood_costs(costs, innovation, gate, bound)
        gate = _ANY_FINITE
    return gnn_assign(costs, gate)


def assign_cascade(
    measurements: np.ndarray,
    measurement_covariances: np.ndarray,
    predicted_positions: np.ndarray,
    predicted_covariances: np.ndarray,
    stages: Sequence[tuple[np.ndarray, bool] | tuple[np.ndarray, bool, float | None]],
    gate: float,
) -> tuple[list[tuple[int, int, int]], list[int]]:
    """A matching cascade: :func:`assign_gated` per stage, on the measurements earlier stages left.

    ``stages`` are ``(track rows, by_likelihood)`` or ``(track rows, by_likelihood, bound)`` in order; positions
    and covariances (N, 2) and (N, 2, 2) are indexed by those rows. Returns ``(measurement, track, stage)``
    triples and the measurements left unassigned.
    """
    pairs: list[tuple[int, int, int]] = []
    unassigned = list(range(len(measurements)))
    for stage, (candidates, by_likelihood, *rest) in enumerate(stages):
        if not unassigned or not len(candidates):
            continue
        rows = np.array(unassigned)
        found = assign_gated(
            measurements[rows],
            measurement_covariances[rows],
            predicted_positions[candidates],
            predicted_covariances[candidates],
            gate,
            by_likelihood=by_likelihood,
            bound=rest[0] if rest else None,
        )
        pairs.extend((int(rows[m]), int(candidates[t]), stage) for m, t in found)
        taken = {int(rows[m]) for m, _ in found}
        unassigned = [m for m in unassigned if m not in taken]
    return pairs, unassigned


def _assign_by_groups(
    measurements, measurement_covariances, predicted_positions, predicted_covariances, gate, by_likelihood, bound=None
):
    rows, cols = candidate_pairs(
        measurements, measurement_covariances, predicted_positions, predicted_covariances, gate
    )
    innovation = measurements[rows] - predicted_positions[cols]
    s_inv = solve_2x2_inverse(measurement_covariances[rows] + predicted_covariances[cols])
    inside = np.einsum("ni,nij,nj->n", innovation, s_inv, innovation) <= gate
    rows, cols = rows[inside], cols[inside]
    if not len(rows):
        return []
    m = len(measurements)
    graph = coo_matrix((np.ones(len(rows)), (rows, m + cols)), shape=(m + len(predicted_positions),) * 2)
    _, labels = connected_components(graph, directed=False)
    group_of = labels[rows]
    order = np.argsort(group_of, kind="stable")
    pairs: list[tuple[int, int]] = []
    for members in np.split(order, np.flatnonzero(np.diff(group_of[order])) + 1):
        group_rows, group_cols = np.unique(rows[members]), np.unique(cols[members])
        found = _assign_dense(
            measurements[group_rows],
            measurement_covariances[group_rows],
            predicted_positions[group_cols],
            predicted_covariances[group_cols],
            gate,
            by_likelihood,
            bound,
        )
        pairs.extend((int(group_rows[a]), int(group_cols[b])) for a, b in found)
    return sorted(pairs)
