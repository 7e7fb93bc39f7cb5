"""Negative information: a lost track predicted into the robot's sensing region and not detected there.

A lost track's position is a Gaussian N(m, P) that spreads while nobody sees the object. Where part of it
lies inside robot i's sensing region V (the bearing sectors and range of :class:`~.scoring.DetectorStatistics`)
and i's detector, which reports an object in view with probability P_D per frame
(``visible_detection_probability``), did not report it, the object is less likely there:

    p(x | not detected) ∝ N(x; m, P) (1 - P_D [x in V]).

That is no Gaussian; it is moment-matched back to one over a fixed set of K standard-normal samples
``x_s = m + C u_s`` (C C^T = P; :data:`SAMPLES`, seeded and whitened, the same every frame), with weights
``w_s = 1 - P_D [x_s in V]``: ``m' = sum w_s x_s / sum w_s`` and ``P'`` their weighted covariance. The
velocity keeps its conditional law given the position, ``v | x ~ N(v + B (x - m), P_vv - B P_xv)`` with
``B = P_vx P^-1``, so ``v' = v + B (m' - m)``, ``P'_vx = B P'`` and ``P'_vv = P_vv - B P_xv + B P' B^T``.

The miss is also evidence on e_t, the probability that the lost track's object is still unaccounted for
(:mod:`.reidentification`): the chance of the miss is ``W = mean w_s`` if it is, 1 if it is not, so
``e_t <- e_t W / (e_t W + 1 - e_t)`` (the missed-detection update of integrated PDA; e_t = 1 stays 1).

Cost: K points per lost track and frame (K = 64). Positions [m] in the robot's local frame; the sensing
region is tested in its body frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .bank import TrackBank

__all__ = ["SAMPLES", "cut_unseen"]

def _whitened_samples(count: int, seed: int) -> np.ndarray:
    """(count, 2) standard-normal draws shifted and scaled to sample mean 0 and sample covariance I exactly, so
    that with nothing in view the moments are reproduced."""
    u = np.random.default_rng(seed).standard_normal((count, 2))
    u -= u.mean(axis=0)
    return u @ np.linalg.inv(np.linalg.cholesky(u.T @ u / count)).T


SAMPLES = _whitened_samples(64, 20261225)
"""The fixed samples u_s (K, 2) of the moment matching (mean 0, covariance I over the set)."""

_MIN_WEIGHT = 1e-6  # of the whole mass: a track all of whose samples fell in view keeps this much


def cut_unseen(
    bank: TrackBank,
    rows: np.ndarray,
    to_body: Callable[[np.ndarray], np.ndarray],
    in_view: Callable[[np.ndarray], np.ndarray],
    detection_probability: float,
) -> None:
    """Condition the lost ``rows`` of ``bank`` (int indices) on not having been detected this frame (module
    docstring). ``to_body`` maps (n, 2) local-frame points into the body frame; ``in_view`` tells which (n, 2)
    body-frame points lie in the sensing region."""
    if not len(rows):
        return
    states, covariances = bank.states[rows], bank.covariances[rows]
    mean, p_xx = states[:, :2], covariances[:, :2, :2]
    chol = np.linalg.cholesky(p_xx)
    points = mean[:, None, :] + np.einsum("nij,kj->nki", chol, SAMPLES)  # (n, K, 2)
    seen = in_view(to_body(points.reshape(-1, 2))).reshape(points.shape[:2])
    if not seen.any():
        return
    touched = seen.any(axis=1)
    rows, states, covariances = rows[touched], states[touched], covariances[touched]
    mean, p_xx, points, seen = mean[touched], p_xx[touched], points[touched], seen[touched]
    weights = np.where(seen, 1.0 - detection_probability, 1.0)
    total = np.maximum(weights.sum(axis=1), _MIN_WEIGHT * len(SAMPLES))
    new_mean = np.einsum("nk,nki->ni", weights, points) / total[:, None]
    centred = points - new_mean[:, None, :]
    new_p_xx = np.einsum("nk,nki,nkj->nij", weights, centred, centred) / total[:, None, None]
    new_p_xx = 0.5 * (new_p_xx + np.swapaxes(new_p_xx, 1, 2)) + np.eye(2) * 1e-9

    p_vx = covariances[:, 2:, :2]
    gain = p_vx @ np.linalg.inv(p_xx)  # B = P_vx P_xx^-1
    out_states = states.copy()
    out_states[:, :2] = new_mean
    out_states[:, 2:] += np.einsum("nij,nj->ni", gain, new_mean - mean)
    out = covariances.copy()
    out[:, :2, :2] = new_p_xx
    out[:, 2:, :2] = gain @ new_p_xx
    out[:, :2, 2:] = np.swapaxes(out[:, 2:, :2], 1, 2)
    gain_t = np.swapaxes(gain, 1, 2)
    out[:, 2:, 2:] = covariances[:, 2:, 2:] - gain @ covariances[:, :2, 2:] + gain @ new_p_xx @ gain_t
    bank.states[rows] = out_states
    bank.covariances[rows] = 0.5 * (out + np.swapaxes(out, 1, 2))

    miss = total / len(SAMPLES)  # W, the chance of the miss if the object is where the track says
    e = bank.existence[rows]
    bank.existence[rows] = e * miss / (e * miss + 1.0 - e)
