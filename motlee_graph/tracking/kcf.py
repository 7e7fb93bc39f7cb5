"""The Kalman-Consensus filter update in information form (paper, Sec. III-C; Olfati-Saber 2009).

For one track of robot i with prior ``(x^+, P^+)``, the measurements of i and of its neighbours, all in
i's local frame, are summed in information form,

    y = sum_j u_j = H^T sum_j R~_j^-1 z~_j,      Y = sum_j U_j = H^T (sum_j R~_j^-1) H,

and the update is

    M = (P^+^-1 + Y)^-1
    x = x^+ + M (y - Y x^+) + M / (1 + ||M||) * sum_{j in N_i} (x_j^+ - x^+)
    P = M,  and at the next step  P^+ = A M A^T + Q,  x^+ = A x.

``||M||`` is the Frobenius norm. The sums are *accumulated* over every neighbour; nothing overwrites them.
``M`` is computed with the Woodbury identity, ``M = P - P H^T (W^-1 + H P H^T)^-1 H P`` with
``W = sum_j R~_j^-1``, which is the same matrix without inverting ``P^+`` and is exactly ``P^+`` for a track
that nobody observed (it coasts: its prior is still propagated by the predictor).

With alignment errors carried as *consider* parameters (``alignment_error: bias``), each neighbour's
measurement is ``z~_j = H x + Lambda_j u_j + v_j``: ``v_j`` white with ``R~_j`` (what ``W`` sums), and
``u_j ~ N(0, I_3)`` the unit alignment error of neighbour j, shared by all its measurements over time. The
update above is linear in the measurements, so the state's sensitivity S_j to ``u_j`` (4x3) follows it,

    S_j = (I - M H^T W H) S_j^+ + M H^T W_j Lambda_j,     and at the next step  S_j^+ = A S_j,

(:func:`consider_update`), and the state's error covariance is ``M + sum_j S_j S_j^T``: the *consider
covariance* of a filter whose gains ignore u, exact for the estimate it produces (the white part M is
independent of u). The consensus term, whose gain is small, is left out of it.
"""

from __future__ import annotations

import numpy as np

from .association import solve_2x2_inverse

__all__ = ["consensus_gain", "consider_update", "kcf_update"]


def consensus_gain(m: np.ndarray) -> np.ndarray:
    """``M / (1 + ||M||_F)`` for a stack (N, 4, 4) of information-form gains."""
    norms = np.sqrt(np.einsum("nij,nij->n", m, m))
    return m / (1.0 + norms)[:, None, None]


def kcf_update(
    prior_states: np.ndarray,
    prior_covariances: np.ndarray,
    info_vectors: np.ndarray,
    info_matrices: np.ndarray,
    consensus: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One KCF step for N tracks.

    Args:
        prior_states: (N, 4) ``x^+`` in the robot's local frame.
        prior_covariances: (N, 4, 4) ``P^+``.
        info_vectors: (N, 2) ``w = sum_j R~_j^-1 z~_j`` (so ``y = H^T w``); zero for unobserved tracks.
        info_matrices: (N, 2, 2) ``W = sum_j R~_j^-1`` (so ``Y = H^T W H``); zero for unobserved tracks.
        consensus: (N, 4) ``sum_{j in N_i} (x_j^+ - x_i^+)``, or None for no consensus term.

    Returns:
        ``(x, M)``: (N, 4) posterior states and (N, 4, 4) posterior covariances.
    """
    n = len(prior_states)
    if n == 0:
        return prior_states.copy(), prior_covariances.copy()
    p = prior_covariances
    m = p.copy()
    x = prior_states.copy()
    observed = np.abs(info_matrices).reshape(n, 4).max(axis=1) > 0
    if observed.any():
        # every track observed (the usual frame): the whole stacks, not copies of them (the same values, and,
        # contiguous, the same memory layout, so the same arithmetic)
        whole = observed.all() and p.flags.c_contiguous and prior_states.flags.c_contiguous
        rows = slice(None) if whole else observed
        po = p[rows]
        w = info_matrices[rows]
        ph = po[:, :, :2]  # P H^T, (n, 4, 2)
        inner = solve_2x2_inverse(w) + po[:, :2, :2]  # W^-1 + H P H^T
        gain = ph @ solve_2x2_inverse(inner)  # (n, 4, 2)
        mo = po - gain @ ph.swapaxes(1, 2)
        mo = 0.5 * (mo + mo.swapaxes(1, 2))
        m[rows] = mo
        xo = prior_states[rows]
        # M (y - Y x^+) = M H^T (w - W H x^+)
        residual = info_vectors[rows] - np.einsum("nij,nj->ni", w, xo[:, :2])
        x[rows] = xo + np.einsum("nij,nj->ni", mo[:, :, :2], residual)
    if consensus is not None:
        x = x + np.einsum("nij,nj->ni", consensus_gain(m), consensus)
    return x, m


def consider_update(
    sensitivities: np.ndarray,
    posterior_covariances: np.ndarray,
    info_matrices: np.ndarray,
    weighted_loadings: np.ndarray,
) -> np.ndarray:
    """``S_j = (I - M H^T W H) S_j^+ + M H^T W_j Lambda_j`` for N tracks and k neighbours.

    Args:
        sensitivities: (N, k, 4, 3) priors ``S_j^+`` (already predicted, ``A S_j``).
        posterior_covariances: (N, 4, 4) ``M`` from :func:`kcf_update`.
        info_matrices: (N, 2, 2) ``W = sum_j R~_j^-1`` over every measurement fused, own included.
        weighted_loadings: (N, k, 2, 3) ``W_j Lambda_j = R~_j^-1 Lambda_j`` of neighbour j's measurement
            (zero where j did not measure the track).

    Returns:
        (N, k, 4, 3) posterior sensitivities.
    """
    m_ht = posterior_covariances[:, :, :2]  # M H^T, (N, 4, 2)
    transfer = np.broadcast_to(np.eye(4), posterior_covariances.shape).copy()
    transfer[:, :, :2] -= m_ht @ info_matrices  # I - M H^T W H: H selects the position columns
    return np.einsum("nij,nkja->nkia", transfer, sensitivities) + np.einsum("nij,nkja->nkia", m_ht, weighted_loadings)
