"""Constant-velocity motion model for objects in the ground plane.

State ``x = (p_x, p_y, v_x, v_y)`` [m, m, m/s, m/s] in the robot's local frame. Over a step of ``dt``
seconds ``x(k+1) = A x(k) + w``, ``w ~ N(0, Q)``, with a continuous white-noise acceleration of power
spectral density ``q = sigma_a^2`` [m^2/s^3] per axis:

    A = [[I, dt I], [0, I]],   Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]].

A lost track (nobody sees it for a while) is moved by :class:`DecayingVelocity`: its velocity is an
Ornstein-Uhlenbeck process of time constant theta [s] and stationary standard deviation sigma_s [m/s] per
axis, ``dv = -v / theta dt + sqrt(2 sigma_s^2 / theta) dW``, so a person who left the view keeps walking
the way they went for a while, then could be anywhere near. Per axis, with ``e = exp(-dt / theta)``:

    A = [[1, theta (1 - e)], [0, e]],
    Q = sigma_s^2 [[theta^2 (2 dt / theta - 3 + 4 e - e^2), theta (1 - e)^2], [theta (1 - e)^2, 1 - e^2]].

:func:`predict_tracks` moves a whole track bank: live tracks by the predictor, lost ones by the decaying
velocity or (without it) by a random walk of the position.
"""

from __future__ import annotations

import numpy as np

from .bank import TrackBank

__all__ = ["ConstantVelocity", "DecayingVelocity", "H", "predict_tracks"]

H = np.hstack([np.eye(2), np.zeros((2, 2))])
"""Measurement matrix: detections observe the position, ``z = H x + v``."""


_CACHED_STEPS = 8  # the dt's a predictor keeps A and Q for


class ConstantVelocity:
    """The predictor: ``predict(x, P, dt)`` for stacks of tracks."""

    def __init__(self, acceleration_noise: float):
        if not acceleration_noise > 0:
            raise ValueError(f"acceleration_noise must be > 0, got {acceleration_noise}")
        self.q = acceleration_noise**2
        self.scale = 1.0
        """Multiplies Q (the online estimate of :mod:`.adaptation`; 1: sigma_a as given)."""
        # (A, Q) per recent dt: frames usually share a few dt's, which differ in their last bits (stamps are
        # sums of a period), so the matrices are kept for several, not just the last
        self._cached: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    @staticmethod
    def transition(dt: float) -> np.ndarray:
        a = np.eye(4)
        a[0, 2] = a[1, 3] = dt
        return a

    def process_noise(self, dt: float) -> np.ndarray:
        q = self.q
        block = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]) * q
        out = np.zeros((4, 4))
        out[0::2, 0::2] = out[1::2, 1::2] = block  # rows and columns (x, vx), then (y, vy)
        return out

    def predict(self, states: np.ndarray, covariances: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``x^+ = A x``, ``P^+ = A P A^T + Q`` for (N, 4) states and (N, 4, 4) covariances."""
        if dt < 0:
            raise ValueError(f"cannot predict backwards in time (dt = {dt})")
        if dt == 0 or len(states) == 0:
            return states.copy(), covariances.copy()
        cached = self._cached.get(dt)
        if cached is None:
            if len(self._cached) >= _CACHED_STEPS:
                self._cached.clear()
            cached = self._cached[dt] = (self.transition(dt), self.process_noise(dt))
        a, q = cached
        predicted = states @ a.T
        cov = a @ covariances @ a.T + q * self.scale
        return predicted, 0.5 * (cov + cov.swapaxes(1, 2))


class DecayingVelocity(ConstantVelocity):
    """The lost tracks' predictor (module docstring): velocity decaying with time constant ``theta`` [s] to a
    stationary standard deviation ``speed_sigma`` [m/s] per axis."""

    def __init__(self, theta: float, speed_sigma: float):
        if not (theta > 0 and speed_sigma > 0):
            raise ValueError(f"theta and speed_sigma must be > 0, got {theta} and {speed_sigma}")
        self.theta, self.variance = theta, speed_sigma**2
        self.scale = 1.0
        self._cached = {}

    def transition(self, dt: float) -> np.ndarray:
        e = np.exp(-dt / self.theta)
        a = np.eye(4)
        a[0, 2] = a[1, 3] = self.theta * (1.0 - e)
        a[2, 2] = a[3, 3] = e
        return a

    def process_noise(self, dt: float) -> np.ndarray:
        th, e = self.theta, np.exp(-dt / self.theta)
        pp = th**2 * (2.0 * dt / th - 3.0 + 4.0 * e - e**2)
        pv = th * (1.0 - e) ** 2
        block = np.array([[pp, pv], [pv, 1.0 - e**2]]) * self.variance
        out = np.zeros((4, 4))
        out[0::2, 0::2] = out[1::2, 1::2] = block  # rows and columns (x, vx), then (y, vy)
        return out


def predict_tracks(
    bank: TrackBank,
    predictor: ConstantVelocity,
    dt: float,
    lost: np.ndarray,
    diffusion: float,
    lost_predictor: ConstantVelocity | None = None,
) -> None:
    """Predict ``bank`` over ``dt`` [s]: ``x^+ = A x``, ``P^+ = A P A^T + Q`` for the live tracks, ``S^+ = A S``
    for every alignment-error sensitivity, and the ``lost`` ones by ``lost_predictor`` (a
    :class:`DecayingVelocity`), or without one (their velocity is then zero) by a random walk of the position,
    ``P_xx += diffusion dt`` per axis (``lost_diffusion`` [m^2/s])."""
    live = ~lost
    if live.any():
        bank.states[live], bank.covariances[live] = predictor.predict(bank.states[live], bank.covariances[live], dt)
    if lost_predictor is not None:
        if lost.any():
            bank.states[lost], bank.covariances[lost] = lost_predictor.predict(
                bank.states[lost], bank.covariances[lost], dt
            )
        lost = np.zeros_like(lost)  # no random walk on top
    if bank.bias_sensitivity.shape[1] and dt > 0:
        # a lost track's velocity rows are zero, so A leaves it as it is
        bank.bias_sensitivity = np.einsum("ij,nkja->nkia", predictor.transition(dt), bank.bias_sensitivity)
    if lost.any() and dt > 0:
        bank.covariances[lost, 0, 0] += diffusion * dt
        bank.covariances[lost, 1, 1] += diffusion * dt
