"""The process-noise level estimated online from this robot's own innovations (recursive maximum likelihood).

The constant-velocity model's white-noise acceleration sigma_a depends on what is tracked (a walking person, a
slow robot) and on the frame rate; one value cannot fit every log. The tracker predicts with
``Q = s * Q(sigma_a)``, and estimates the scale s from the innovations ``nu = z - H x^-`` of its own detections
of confirmed, live tracks, ``nu ~ N(0, S)``, ``S = R + C``, ``C = H P^- H^T`` the predicted position
covariance. To first order C scales with s (a track's prediction uncertainty is made of process noise, once
its start is forgotten), so the score and the Fisher information of ``ln s`` per innovation are

    g = (nu^T S^-1 C S^-1 nu - tr(S^-1 C)) / 2,        F = tr(S^-1 C S^-1 C) / 2,

and each frame takes the step ``ln s += sum g / (F_window + F_0)``, ``F_window`` the information of the last
``memory`` frames (exponential forgetting) and ``F_0`` a prior worth 20 innovations that hold all of the
prediction's uncertainty. Where the sensor noise dominates S (C << R) an innovation says little about s and
moves it little. s stays within [``scale_min``, ``scale_max``]. Measured (docs/benchmark.md): s settles at
0.13-0.22 on the benchmark's simulated walkers and at 0.01-0.28 on the robots of MRCLAM dataset 6.
"""

from __future__ import annotations

import math

import numpy as np

from .association import solve_2x2_inverse

__all__ = ["ProcessNoiseScale"]

_PRIOR_INFORMATION = 20 * 1.0  # 20 innovations where C dominates S: F = tr(I I) / 2 = 1 each


class ProcessNoiseScale:
    """The scale s of the process noise (module docstring); ``scale`` is the current estimate."""

    def __init__(self, memory: float, scale_min: float, scale_max: float):
        if not (memory >= 1 and 0 < scale_min <= 1 <= scale_max):
            raise ValueError(
                f"ProcessNoiseScale needs memory >= 1 and scale_min <= 1 <= scale_max, "
                f"got {memory}, {scale_min}, {scale_max}"
            )
        self.forget = 1.0 - 1.0 / memory
        self.bounds = (math.log(scale_min), math.log(scale_max))
        self.log_scale = 0.0
        self.information = 0.0

    @property
    def scale(self) -> float:
        return math.exp(self.log_scale)

    def observe(self, innovations: np.ndarray, noise: np.ndarray, predicted: np.ndarray) -> None:
        """One frame's (n, 2) innovations, their (n, 2, 2) measurement covariances R and predicted position
        covariances C (S = R + C)."""
        self.information *= self.forget
        if not len(innovations):
            return
        s_inv = solve_2x2_inverse(noise + predicted)
        a = s_inv @ predicted  # S^-1 C
        weighted = np.einsum("ni,nij,nj->n", innovations, a @ s_inv, innovations)
        score = 0.5 * float((weighted - np.trace(a, axis1=1, axis2=2)).sum())
        self.information += 0.5 * float(np.einsum("nij,nji->", a, a))
        step = score / (self.information + _PRIOR_INFORMATION)
        self.log_scale = min(max(self.log_scale + step, self.bounds[0]), self.bounds[1])
