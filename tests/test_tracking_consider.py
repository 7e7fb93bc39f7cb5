"""The alignment error as a bias (``alignment_error: bias``): the consider covariance of the KCF.

* The pure update: over many runs that each draw one alignment error for the whole run, the error of the
  filtered state has the covariance ``M + S S^T`` that :func:`consider_update` tracks. ``M`` alone, what a
  filter believes when it ignores the bias, is far too small.
* The tracker: a robot that sees an object only through a neighbour carries that neighbour's bias in full
  (``S -> [Lambda; 0]``) and reports it in the track's covariance. The white treatment of eqs. 2-3
  averages it away instead, and blurs the velocity.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from motlee_graph.config import ConfigError, TrackerConfig, load_config
from motlee_graph.geometry import covariance_sqrt, pose_jacobians, rotation
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker, kcf_update
from motlee_graph.tracking.exchange import alignment_policy
from motlee_graph.tracking.kcf import consider_update
from motlee_graph.tracking.motion import ConstantVelocity

IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))


def test_consider_covariance_is_the_monte_carlo_error_covariance_under_a_shared_bias():
    rng = np.random.default_rng(77)
    runs, frames, dt, q = 4000, 60, 0.1, 0.5
    model = ConstantVelocity(np.sqrt(q))
    a, big_q = model.transition(dt), model.process_noise(dt)
    r_own = np.array([[0.04, 0.01], [0.01, 0.03]])
    r_neighbor = np.array([[0.02, 0.0], [0.0, 0.05]])
    loading = rng.normal(size=(2, 3)) * 0.2  # Lambda: the neighbour's error is Lambda u, u ~ N(0, I_3)
    p0 = np.diag([0.5, 0.5, 1.0, 1.0])
    truth = rng.multivariate_normal(np.zeros(4), np.diag([4.0, 4.0, 1.0, 1.0]), runs)
    x = truth + rng.multivariate_normal(np.zeros(4), p0, runs)
    p = np.broadcast_to(p0, (runs, 4, 4)).copy()
    s = np.zeros((runs, 1, 4, 3))
    u = rng.normal(size=(runs, 3))  # one alignment error per run, for all its frames
    w_own, w_neighbor = np.linalg.inv(r_own), np.linalg.inv(r_neighbor)
    for k in range(frames):
        truth = truth @ a.T + rng.multivariate_normal(np.zeros(4), big_q, runs)
        x, p, s = x @ a.T, a @ p @ a.T + big_q, np.einsum("ij,nkja->nkia", a, s)
        z_neighbor = truth[:, :2] + u @ loading.T + rng.multivariate_normal(np.zeros(2), r_neighbor, runs)
        vectors = z_neighbor @ w_neighbor.T
        matrices = np.broadcast_to(w_neighbor, (runs, 2, 2)).copy()
        if k % 4 == 0:  # this robot measures the object itself now and then
            z_own = truth[:, :2] + rng.multivariate_normal(np.zeros(2), r_own, runs)
            vectors = vectors + z_own @ w_own.T
            matrices = matrices + w_own
        x, p = kcf_update(x, p, vectors, matrices)
        weighted = np.broadcast_to(w_neighbor @ loading, (runs, 1, 2, 3))
        s = consider_update(s, p, matrices, weighted)
    errors = x - truth
    total = p + np.einsum("nkia,nkja->nij", s, s)
    nees_total = np.einsum("ni,nij,nj->n", errors, np.linalg.inv(total), errors)
    nees_white = np.einsum("ni,nij,nj->n", errors, np.linalg.inv(p), errors)
    # mean of chi2(4) over 4000 runs: 4 +- 0.045 (one sigma)
    assert abs(nees_total.mean() - 4.0) < 0.2
    assert nees_white.mean() > 6.0
    empirical = np.cov(errors.T)
    np.testing.assert_allclose(empirical[:2, :2], total[0, :2, :2], rtol=0.1)


def test_consider_update_leaves_unobserved_tracks_and_adds_the_bias_of_a_lone_source():
    rng = np.random.default_rng(5)
    prior = rng.normal(size=(2, 1, 4, 3))
    covariance = np.eye(4)[None].repeat(2, 0) * 0.3
    info = np.zeros((2, 2, 2))
    info[1] = np.eye(2) * 1e6  # a nearly exact measurement: the position takes on its error
    loading = rng.normal(size=(2, 3))
    weighted = np.zeros((2, 1, 2, 3))
    weighted[1, 0] = info[1] @ loading
    m = covariance.copy()
    m[1] = (
        covariance[1]
        - covariance[1][:, :2] @ np.linalg.inv(np.linalg.inv(info[1]) + covariance[1][:2, :2]) @ (covariance[1][:2])
    )
    out = consider_update(prior, m, info, weighted)
    np.testing.assert_array_equal(out[0], prior[0])
    np.testing.assert_allclose(out[1, 0, :2], loading, atol=1e-4)


def detection(point) -> Detection:
    return Detection("person", np.asarray(point, dtype=float), np.eye(2) * 0.01)


SPEED = 0.1  # m/s along x


def run_pair(alignment_error: str, frames: int = 120, acceleration_noise: float = 0.3):
    """alpha sees a person walking; bravo sees it only through alpha, with alignment covariance sigma."""
    cfg = TrackerConfig(
        own_pose_uncertainty="none", acceleration_noise=acceleration_noise, alignment_error=alignment_error
    )
    alpha, bravo = KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)
    sigma = np.diag([0.05**2, 0.08**2, np.radians(1.5) ** 2])
    for k in range(frames):
        stamp = 0.1 * k
        alpha.begin_frame(stamp, IDENTITY, ZERO3, [detection([4.0 + SPEED * stamp, 2.0])])
        bravo.begin_frame(stamp, IDENTITY, ZERO3, [])
        to_bravo = alpha.exchange_for("bravo", IDENTITY, sigma)
        to_alpha = bravo.exchange_for("alpha", IDENTITY, sigma)
        alpha.fuse([to_alpha])
        bravo.fuse([to_bravo])
    return alpha, bravo, sigma, to_bravo


def test_a_track_seen_only_through_a_neighbour_carries_its_bias_in_full():
    alpha, bravo, sigma, last = run_pair("bias")
    assert last.bias_loadings is not None
    (track,) = bravo.confirmed_tracks()
    slot = bravo.bank.bias_senders.index("alpha")
    row = bravo.bank.index()[track.id]
    root = covariance_sqrt(sigma)
    loading = pose_jacobians(rotation(0.0), np.array([[4.0 + SPEED * 11.9, 2.0]]))[0] @ root
    np.testing.assert_allclose(bravo.bank.bias_sensitivity[row, slot, :2], loading, atol=2e-3)
    # the heading error rotates the measured motion, so the velocity carries a (small) bias too: K_v L
    velocity_loading = pose_jacobians(rotation(0.0), np.array([[SPEED, 0.0]]))[0] @ root
    velocity_loading[:, :2] = 0.0
    np.testing.assert_allclose(bravo.bank.bias_sensitivity[row, slot, 2:], velocity_loading, atol=2e-4)
    bias = loading @ loading.T
    covariance = np.asarray(track.covariance)
    np.testing.assert_allclose(covariance[:2, :2], bravo.bank.covariances[row, :2, :2] + bias, atol=2e-4)
    # alpha measures the object itself: no alignment bias in its own track
    assert alpha.bank.bias_sensitivity.shape[1] == 1
    np.testing.assert_array_equal(alpha.bank.bias_sensitivity, 0.0)


def test_white_noise_of_the_same_size_is_averaged_away_and_blurs_the_velocity():
    """Sigma as white noise (eqs. 2-3): the track's position looks far more certain than it is, since each
    frame's alignment error is taken as new, and its velocity less certain. The bias keeps both right
    (the Monte-Carlo test above checks the consider covariance itself)."""
    _, bravo_bias, _, _ = run_pair("bias")
    _, bravo_white, _, last = run_pair("white")
    assert last.bias_loadings is None
    (biased,), (white,) = bravo_bias.confirmed_tracks(), bravo_white.confirmed_tracks()
    biased, white = np.asarray(biased.covariance), np.asarray(white.covariance)
    assert np.trace(biased[:2, :2]) > 2 * np.trace(white[:2, :2])
    assert np.trace(white[2:, 2:]) > 1.2 * np.trace(biased[2:, 2:])


def test_a_bias_of_zero_changes_nothing():
    """With Sigma = 0 the two treatments are the same filter, also where both robots measure the object."""
    outputs = []
    for mode in ("white", "bias"):
        cfg = TrackerConfig(own_pose_uncertainty="none", alignment_error=mode)
        alpha, bravo = KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)
        for k in range(40):
            alpha.begin_frame(0.1 * k, IDENTITY, ZERO3, [detection([4.0, 2.0 + 0.01 * k])])
            bravo.begin_frame(0.1 * k, IDENTITY, ZERO3, [detection([4.05, 2.0 + 0.01 * k])] if k % 3 else [])
            to_bravo = alpha.exchange_for("bravo", IDENTITY, ZERO3)
            to_alpha = bravo.exchange_for("alpha", IDENTITY, ZERO3)
            alpha.fuse([to_alpha])
            bravo.fuse([to_bravo])
        outputs.append((bravo.bank.states.copy(), bravo.bank.total_covariances().copy()))
    np.testing.assert_allclose(outputs[0][0], outputs[1][0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(outputs[0][1], outputs[1][1], rtol=1e-12, atol=1e-12)


def test_unknown_alignment_error_is_refused():
    with pytest.raises(ConfigError, match="alignment_error"):
        load_config({"tracker": {"alignment_error": "colored"}})


@pytest.mark.parametrize(
    ("setting", "smoothed", "expected"),
    [("auto", True, "bias"), ("auto", False, "white"), ("white", True, "white"), ("bias", False, "bias")],
)
def test_the_tracker_config_decides_the_error_model_from_the_kind_of_estimate(setting, smoothed, expected):
    config = TrackerConfig(alignment_error=setting, coupling_sigma=0.7)
    assert alignment_policy(config, smoothed) == ((0.7 if smoothed else None), expected)


def test_moved_alignment_keys_are_named_with_their_new_place():
    for section in ("graph", "arun"):
        with pytest.raises(
            ConfigError, match=f"alignment.{section}.alignment_error' moved to 'tracker.alignment_error"
        ):
            load_config({"alignment": {section: {"alignment_error": "white"}}})
    with pytest.raises(ConfigError, match=r"moved to 'tracker\.coupling_sigma'"):
        load_config({"alignment": {"graph": {"coupling_sigma": 0.5}}})
