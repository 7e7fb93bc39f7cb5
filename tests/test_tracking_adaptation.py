"""The online process-noise scale (:mod:`motlee_graph.tracking.adaptation`): it recovers the acceleration noise of
simulated constant-velocity targets that a Kalman filter with the scaled model tracks."""

import numpy as np
import pytest

from motlee_graph.tracking.adaptation import ProcessNoiseScale
from motlee_graph.tracking.motion import ConstantVelocity

H = np.hstack([np.eye(2), np.zeros((2, 2))])


def _track(true_sigma_a: float, model_sigma_a: float, measurement_sigma: float, frames: int, seed: int) -> float:
    """Filter a target whose white-noise acceleration is ``true_sigma_a`` with the model's ``model_sigma_a`` and
    the online scale; returns the scale at the end."""
    rng = np.random.default_rng(seed)
    dt = 0.1
    truth = ConstantVelocity(true_sigma_a)
    a, q_true = truth.transition(dt), truth.process_noise(dt)
    model = ConstantVelocity(model_sigma_a)
    adapter = ProcessNoiseScale(300.0, 0.01, 10.0)
    r = np.eye(2) * measurement_sigma**2
    x_true = np.array([0.0, 0.0, 1.0, 0.0])
    x, p = x_true.copy(), np.diag([r[0, 0], r[1, 1], 1.0, 1.0])
    for _ in range(frames):
        x_true = a @ x_true + rng.multivariate_normal(np.zeros(4), q_true)
        states, covs = model.predict(x[None], p[None], dt)
        x, p = states[0], covs[0]
        z = H @ x_true + rng.multivariate_normal(np.zeros(2), r)
        nu = z - H @ x
        predicted = H @ p @ H.T
        adapter.observe(nu[None], r[None], predicted[None])
        model.scale = adapter.scale
        s = predicted + r
        gain = p @ H.T @ np.linalg.inv(s)
        x, p = x + gain @ nu, (np.eye(4) - gain @ H) @ p
    return adapter.scale


@pytest.mark.parametrize("seed", [0, 1])
def test_the_scale_falls_to_a_gently_accelerating_targets_level(seed):
    # true sigma_a 0.3 m/s^2 against the model's 1: Q is (0.3)^2 = 0.09 of the model's
    scale = _track(0.3, 1.0, 0.05, 3000, seed)
    assert 0.09 / 2.5 < scale < 0.09 * 2.5


@pytest.mark.parametrize("seed", [0, 1])
def test_the_scale_stays_near_one_where_the_model_is_right(seed):
    assert 0.5 < _track(1.0, 1.0, 0.05, 3000, seed) < 2.0


def test_the_scale_rises_for_a_target_that_accelerates_harder_than_modelled():
    assert _track(2.0, 1.0, 0.05, 3000, 0) > 2.0


def test_innovations_dominated_by_the_sensor_noise_hardly_move_it():
    adapter = ProcessNoiseScale(300.0, 0.01, 10.0)
    rng = np.random.default_rng(3)
    noise = np.eye(2)[None] * 1.0
    predicted = np.eye(2)[None] * 1e-4  # C << R: each innovation says little about s
    for _ in range(200):
        adapter.observe(rng.normal(size=(1, 2)) * 0.1, noise, predicted)  # far smaller than S predicts
    assert adapter.scale > 0.95


def test_the_scale_stays_within_its_bounds_and_bad_settings_are_refused():
    adapter = ProcessNoiseScale(10.0, 0.5, 2.0)
    for _ in range(100):
        adapter.observe(np.full((1, 2), 100.0), np.eye(2)[None] * 0.01, np.eye(2)[None])
    assert adapter.scale == pytest.approx(2.0)
    for _ in range(1000):
        adapter.observe(np.zeros((1, 2)), np.eye(2)[None] * 0.01, np.eye(2)[None])
    assert adapter.scale == pytest.approx(0.5)
    with pytest.raises(ValueError, match="scale_min"):
        ProcessNoiseScale(10.0, 2.0, 3.0)
