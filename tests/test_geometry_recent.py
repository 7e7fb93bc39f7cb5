"""The geometry helpers that keep their last results (rotation, covariance_sqrt) give exactly what a fresh
computation gives, read-only, and tell apart inputs that differ only in the sign of a zero."""

from __future__ import annotations

import numpy as np
import pytest

from motlee_graph import geometry
from motlee_graph.geometry import covariance_sqrt, rotation


def fresh_rotation(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_rotation_is_the_fresh_one_bit_for_bit_and_read_only():
    rng = np.random.default_rng(0)
    for theta in [*rng.uniform(-np.pi, np.pi, 200), 0.0, np.pi]:
        for _ in range(2):  # the second call is served from the kept results
            got = rotation(theta)
            assert got.tobytes() == fresh_rotation(theta).tobytes()
    with pytest.raises(ValueError):
        rotation(0.3)[0, 0] = 2.0


def test_rotation_of_minus_zero_keeps_its_signed_zeros():
    plus, minus = rotation(0.0), rotation(-0.0)
    assert np.signbit(plus[1, 0]) != np.signbit(minus[1, 0])
    assert minus.tobytes() == fresh_rotation(-0.0).tobytes()


def test_covariance_sqrt_is_the_fresh_one_bit_for_bit_and_read_only():
    rng = np.random.default_rng(1)
    for _ in range(100):
        a = rng.normal(size=(3, 3))
        sigma = a @ a.T
        first, second = covariance_sqrt(sigma), covariance_sqrt(sigma.copy())
        values, vectors = np.linalg.eigh(geometry.symmetrize(sigma))
        expected = geometry.symmetrize((vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T)
        assert first.tobytes() == second.tobytes() == expected.tobytes()
        np.testing.assert_allclose(first @ first.T, sigma, atol=1e-10)
    with pytest.raises(ValueError):
        covariance_sqrt(np.eye(3))[0, 0] = 0.0


def test_kept_results_stay_bounded():
    for theta in np.linspace(0.0, 1.0, 1000):
        rotation(theta)
    assert len(geometry._ROTATIONS.results) <= geometry._ROTATIONS.size
