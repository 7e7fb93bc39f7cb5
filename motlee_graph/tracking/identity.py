"""Keeping identities across gaps: what a track remembers of its last observation, and the
observation-centric re-update of a lost track on its return (after OC-SORT, Cao et al., CVPR 2023).

A coasting or lost track's velocity is a prediction that grew stale while nobody saw it; on its return the
observations themselves say how it moved. With p_seen (covariance P_seen) the track's updated position the
last time some robot observed it, at t_seen, and z (covariance R) the measurement that re-acquires it at t,
``tau = t - t_seen`` [s], the track restarts at

    x = (z, (z - p_seen) / tau),
    P = [[R, R / tau], [R / tau, (R + P_seen) / tau^2 + sigma_a^2 tau / 3 I]],

the velocity block at most ``initial_speed_sigma^2`` per axis: the mean velocity over the gap differs from
the current one by the acceleration in between (white, of intensity ``sigma_a^2``). Positions are in the
robot's local frame [m], velocities [m/s].
"""

from __future__ import annotations

import numpy as np

from .bank import TrackBank

__all__ = ["gap_restart", "remember_seen"]

_MIN_GAP = 1e-3  # [s]


def remember_seen(bank: TrackBank, observed: np.ndarray, stamp: float) -> None:
    """After the update: the ``observed`` rows (bool) were seen at ``stamp`` [s] where they now are."""
    bank.seen_positions[observed] = bank.states[observed, :2]
    bank.seen_covariances[observed] = bank.covariances[observed, :2, :2]
    bank.seen_stamps[observed] = stamp


def gap_restart(
    bank: TrackBank,
    row: int,
    point: np.ndarray,
    covariance: np.ndarray,
    stamp: float,
    acceleration_noise: float,
    speed_sigma: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The state (4,) and covariance (4, 4) that row ``row`` restarts with when ``point`` (2,) with
    ``covariance`` (2, 2) re-acquires it at ``stamp`` (module docstring)."""
    tau = max(stamp - float(bank.seen_stamps[row]), _MIN_GAP)
    state = np.concatenate([point, (point - bank.seen_positions[row]) / tau])
    velocity = (covariance + bank.seen_covariances[row]) / tau**2 + np.eye(2) * acceleration_noise**2 * tau / 3.0
    cross = covariance / tau
    ceiling = speed_sigma**2
    scale = np.sqrt(np.minimum(np.diag(velocity), ceiling) / np.diag(velocity))
    velocity = velocity * np.outer(scale, scale)  # capped per axis, still a covariance
    cross = cross * scale[None, :]
    out = np.zeros((4, 4))
    out[:2, :2] = covariance
    out[:2, 2:] = cross
    out[2:, :2] = cross.T
    out[2:, 2:] = velocity
    return state, 0.5 * (out + out.T)
