"""The Kalman-Consensus filter against independent textbook Kalman filters.

* One robot: ``kcf_update`` and a single-robot :class:`KCFTracker` equal a plain Kalman filter (predict with
  A, Q; update with K = P H^T (H P H^T + R)^-1) to round-off.
* N robots, all-to-all, perfectly aligned: every robot's fused estimate equals a centralised Kalman filter
  over all robots' measurements (exactly when the robots share their first detection, after a burn-in when
  each initialises from its own), also when only one robot sees the object.
* Consistency: on simulated constant-velocity targets with matched noise the tracker's NEES is chi-square.

The reference filter here is written from the textbook, independently of ``motlee_graph.tracking.motion``.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker, kcf_update

IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
EXACT = dict(rtol=1e-10, atol=1e-10)  # "exactly": round-off of a few hundred 4x4 updates


def cv_model(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Textbook constant-velocity model, state (x, y, vx, vy), white-noise acceleration of PSD q."""
    a = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    q1 = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    big_q = np.zeros((4, 4))
    big_q[np.ix_([0, 2], [0, 2])] = q1
    big_q[np.ix_([1, 3], [1, 3])] = q1
    return a, big_q


class ReferenceKF:
    """Plain Kalman filter; ``update`` takes one or several (stacked) position measurements."""

    def __init__(self, x: np.ndarray, p: np.ndarray, q: float):
        self.x = np.array(x, dtype=float)
        self.p = np.array(p, dtype=float)
        self.q = q

    def predict(self, dt: float) -> None:
        a, big_q = cv_model(dt, self.q)
        self.x = a @ self.x
        self.p = a @ self.p @ a.T + big_q

    def update(self, zs, rs) -> None:
        zs = [np.asarray(z, dtype=float) for z in zs]
        n = len(zs)
        h = np.vstack([H] * n)
        r = np.zeros((2 * n, 2 * n))
        for k, rk in enumerate(rs):
            r[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = rk
        s = h @ self.p @ h.T + r
        gain = self.p @ h.T @ np.linalg.inv(s)
        self.x = self.x + gain @ (np.concatenate(zs) - h @ self.x)
        i_kh = np.eye(4) - gain @ h
        self.p = i_kh @ self.p @ i_kh.T + gain @ r @ gain.T  # Joseph form


def random_spd2(rng, scale):
    a = rng.normal(size=(2, 2)) * scale
    return a @ a.T + np.eye(2) * scale**2 * 0.2


def initial(z, r, speed_sigma):
    x = np.array([z[0], z[1], 0.0, 0.0])
    p = np.zeros((4, 4))
    p[:2, :2] = r
    p[2, 2] = p[3, 3] = speed_sigma**2
    return x, p


def config(**overrides) -> TrackerConfig:
    """A tracker that starts a confirmed track at the first detection, with the sensor noise only."""
    base = dict(
        own_pose_uncertainty="none",
        confirm_hits=1,
        confirmation="hits",  # these tests count hits (the track score has its own tests)
        gate_probability=1 - 1e-9,
        track_gate_probability=1 - 1e-9,
        acceleration_noise=0.7,
        initial_speed_sigma=1.2,
        report_max_coast_std=None,  # these tests read coasting tracks too
        process_noise_memory_frames=None,  # compared with Kalman filters of the configured Q
    )
    base.update(overrides)
    return TrackerConfig(**base)


def simulate_target(rng, frames, dt, q, speed_sigma, start=(3.0, -2.0)):
    """A constant-velocity target with white-noise acceleration; initial velocity ~ N(0, speed_sigma^2)."""
    x = np.array([start[0], start[1], *rng.normal(size=2) * speed_sigma])
    a, big_q = cv_model(dt, q)
    truth = [x]
    for _ in range(frames - 1):
        x = a @ x + rng.multivariate_normal(np.zeros(4), big_q)
        truth.append(x)
    return np.array(truth)


def measure(rng, position, r):
    return position + rng.multivariate_normal(np.zeros(2), r)


def step_team(trackers, stamp, detections, alignment_cov=ZERO3):
    """One synchronous KCF frame for all-to-all perfectly aligned robots."""
    for t in trackers:
        t.begin_frame(stamp, IDENTITY, ZERO3, detections.get(t.robot, ()))
    inbox = {t.robot: [] for t in trackers}
    for t in trackers:
        for other in trackers:
            if other is not t:
                inbox[other.robot].append(t.exchange_for(other.robot, IDENTITY, alignment_cov))
    for t in trackers:
        t.fuse(inbox[t.robot])


def only_track(tracker):
    tracks = tracker.confirmed_tracks()
    assert len(tracks) == 1, [t.id for t in tracks]
    track = tracks[0]
    return track, np.concatenate([track.position, track.velocity]), np.asarray(track.covariance)


# --------------------------------------------------------------------------------------------- one robot


def test_kcf_update_equals_textbook_kalman_filter():
    """Three independent tracks, stacked; random steps, some unobserved (the prior must pass unchanged)."""
    rng = np.random.default_rng(2024)
    q = 0.49
    n = 3
    refs = [ReferenceKF(*initial(rng.normal(size=2) * 5, random_spd2(rng, 0.2), 1.0), q) for _ in range(n)]
    states = np.array([r.x for r in refs])
    covs = np.array([r.p for r in refs])
    a_model = None
    for step in range(80):
        dt = float(rng.uniform(0.05, 0.2))
        a_model, big_q = cv_model(dt, q)
        states = states @ a_model.T
        covs = a_model @ covs @ a_model.T + big_q
        vectors = np.zeros((n, 2))
        matrices = np.zeros((n, 2, 2))
        for k, ref in enumerate(refs):
            ref.predict(dt)
            if (step + k) % 4 == 3:
                continue  # nobody observes track k this step
            z = ref.x[:2] + rng.normal(size=2) * 0.3
            r = random_spd2(rng, 0.15)
            ref.update([z], [r])
            vectors[k] = np.linalg.solve(r, z)
            matrices[k] = np.linalg.inv(r)
        states, covs = kcf_update(states, covs, vectors, matrices, consensus=None)
        for k, ref in enumerate(refs):
            np.testing.assert_allclose(states[k], ref.x, **EXACT, err_msg=f"step {step}, track {k}")
            np.testing.assert_allclose(covs[k], ref.p, **EXACT, err_msg=f"step {step}, track {k}")
    # a zero consensus sum is no consensus
    zero, _ = kcf_update(states, covs, vectors, matrices, consensus=np.zeros((n, 4)))
    plain, _ = kcf_update(states, covs, vectors, matrices, consensus=None)
    np.testing.assert_array_equal(zero, plain)


def test_kcf_update_with_summed_information_equals_a_stacked_update():
    rng = np.random.default_rng(5)
    x, p = initial(np.array([1.0, 2.0]), random_spd2(rng, 0.3), 1.0)
    x[2:] = [0.4, -0.3]
    zs = [rng.normal(size=2) + x[:2] for _ in range(4)]
    rs = [random_spd2(rng, s) for s in (0.1, 0.3, 0.5, 1.0)]
    ref = ReferenceKF(x, p, 1.0)
    ref.update(zs, rs)
    w = sum(np.linalg.solve(r, z) for z, r in zip(zs, rs, strict=True))
    big_w = sum(np.linalg.inv(r) for r in rs)
    post, post_cov = kcf_update(x[None], p[None], w[None], big_w[None])
    np.testing.assert_allclose(post[0], ref.x, **EXACT)
    np.testing.assert_allclose(post_cov[0], ref.p, **EXACT)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_single_robot_tracker_equals_textbook_kalman_filter(seed):
    rng = np.random.default_rng(seed)
    cfg = config()
    q = cfg.acceleration_noise**2
    dt = 0.1
    truth = simulate_target(rng, 60, dt, q, 1.0)
    tracker = KCFTracker("alpha", cfg)
    ref = None
    for k, x_true in enumerate(truth):
        r = random_spd2(rng, 0.1)
        z = measure(rng, x_true[:2], r)
        tracker.begin_frame(k * dt, IDENTITY, ZERO3, [Detection("person", z, r)])
        tracker.fuse([])
        if ref is None:
            ref = ReferenceKF(*initial(z, r, cfg.initial_speed_sigma), q)
        else:
            ref.predict(dt)
            ref.update([z], [r])
        track, state, cov = only_track(tracker)
        assert track.id == "alpha.0"
        np.testing.assert_allclose(state, ref.x, **EXACT, err_msg=f"frame {k}")
        np.testing.assert_allclose(cov, ref.p, **EXACT, err_msg=f"frame {k}")


def test_single_robot_tracker_on_a_moving_robot_equals_kalman_filter_on_transformed_measurements():
    """Exact odometry T_k (zero covariance): detections z_body map to T_k z_body with covariance R R_b R^T."""
    rng = np.random.default_rng(17)
    cfg = config()
    q = cfg.acceleration_noise**2
    dt = 0.1
    truth = simulate_target(rng, 50, dt, q, 1.0)
    tracker = KCFTracker("alpha", cfg)
    ref = None
    for k, x_true in enumerate(truth):
        pose = gtsam.Pose2(0.3 * k * dt, -0.1 * k * dt, 0.5 + 0.2 * k * dt)
        r_body = random_spd2(rng, 0.1)
        z_body = pose.transformTo(measure(rng, x_true[:2], np.zeros((2, 2)))) + rng.multivariate_normal(
            np.zeros(2), r_body
        )
        rot = pose.rotation().matrix()
        z, r = pose.transformFrom(z_body), rot @ r_body @ rot.T
        tracker.begin_frame(k * dt, pose, ZERO3, [Detection("person", z_body, r_body)])
        tracker.fuse([])
        if ref is None:
            ref = ReferenceKF(*initial(z, r, cfg.initial_speed_sigma), q)
        else:
            ref.predict(dt)
            ref.update([z], [r])
        _, state, cov = only_track(tracker)
        np.testing.assert_allclose(state, ref.x, **EXACT, err_msg=f"frame {k}")
        np.testing.assert_allclose(cov, ref.p, **EXACT, err_msg=f"frame {k}")


# --------------------------------------------------------------------------------------------- N robots

ROBOTS = ("alpha", "bravo", "charlie")


def test_team_with_a_shared_first_detection_equals_centralised_kalman_filter():
    """All three robots see the object every frame; they start from one common detection, so their priors
    agree, the consensus term vanishes and the KCF is the centralised filter over the stacked measurements."""
    rng = np.random.default_rng(99)
    cfg = config()
    q = cfg.acceleration_noise**2
    dt = 0.1
    truth = simulate_target(rng, 50, dt, q, 1.0)
    trackers = [KCFTracker(name, cfg) for name in ROBOTS]
    noise = {name: random_spd2(rng, s) for name, s in zip(ROBOTS, (0.05, 0.1, 0.2), strict=True)}
    ref = None
    for k, x_true in enumerate(truth):
        if k == 0:
            r0 = noise["alpha"]
            z0 = measure(rng, x_true[:2], r0)
            detections = {name: [Detection("person", z0, r0)] for name in ROBOTS}
            ref = ReferenceKF(*initial(z0, r0, cfg.initial_speed_sigma), q)
        else:
            zs = {name: measure(rng, x_true[:2], noise[name]) for name in ROBOTS}
            detections = {name: [Detection("person", zs[name], noise[name])] for name in ROBOTS}
            ref.predict(dt)
            ref.update([zs[n] for n in ROBOTS], [noise[n] for n in ROBOTS])
        step_team(trackers, k * dt, detections)
        for tracker in trackers:
            _, state, cov = only_track(tracker)
            np.testing.assert_allclose(state, ref.x, **EXACT, err_msg=f"{tracker.robot}, frame {k}")
            np.testing.assert_allclose(cov, ref.p, **EXACT, err_msg=f"{tracker.robot}, frame {k}")
    # the neighbours' tracks were mapped onto the local one, not duplicated
    assert trackers[0].mappings[("bravo", "bravo.0")] == "alpha.0"
    assert trackers[0].mappings[("charlie", "charlie.0")] == "alpha.0"


def test_team_with_own_first_detections_converges_to_centralised_kalman_filter():
    """Each robot starts from its own first detection: after a burn-in every fused estimate agrees with the
    centralised filter (initialised from the fused first detections) to a small fraction of its std."""
    rng = np.random.default_rng(7)
    cfg = config()
    q = cfg.acceleration_noise**2
    dt = 0.1
    frames, burn_in = 80, 30
    truth = simulate_target(rng, frames, dt, q, 1.0)
    trackers = [KCFTracker(name, cfg) for name in ROBOTS]
    noise = {name: random_spd2(rng, s) for name, s in zip(ROBOTS, (0.05, 0.1, 0.2), strict=True)}
    ref = None
    worst_state, worst_cov = 0.0, 0.0
    first_gap = None
    for k, x_true in enumerate(truth):
        zs = {name: measure(rng, x_true[:2], noise[name]) for name in ROBOTS}
        detections = {name: [Detection("person", zs[name], noise[name])] for name in ROBOTS}
        if ref is None:
            info = sum(np.linalg.inv(noise[n]) for n in ROBOTS)
            r0 = np.linalg.inv(info)
            z0 = r0 @ sum(np.linalg.solve(noise[n], zs[n]) for n in ROBOTS)
            ref = ReferenceKF(*initial(z0, r0, cfg.initial_speed_sigma), q)
        else:
            ref.predict(dt)
            ref.update([zs[n] for n in ROBOTS], [noise[n] for n in ROBOTS])
        step_team(trackers, k * dt, detections)
        std = np.sqrt(np.diag(ref.p))
        gaps = [np.abs(only_track(t)[1] - ref.x) / std for t in trackers]
        if k == 1:
            first_gap = max(g.max() for g in gaps)
        if k >= burn_in:
            for tracker in trackers:
                _, state, cov = only_track(tracker)
                worst_state = max(worst_state, float(np.max(np.abs(state - ref.x) / std)))
                worst_cov = max(worst_cov, float(np.max(np.abs(cov - ref.p)) / np.max(np.abs(ref.p))))
    # measured (seed 7): worst state gap 2e-8 std, worst covariance gap 1e-14 relative
    assert worst_state < 1e-5, worst_state
    assert worst_cov < 1e-9, worst_cov
    assert first_gap > 10 * worst_state  # they did start apart: the test is not trivially satisfied
    # the team agreed on one track, mapped across robots
    assert {len(t.confirmed_tracks()) for t in trackers} == {1}


def test_object_seen_by_one_robot_is_tracked_by_all_through_the_exchange():
    """Only alpha sees the object; bravo and charlie adopt alpha's track and fuse alpha's measurements, so all
    three equal the Kalman filter on alpha's measurements and report it under alpha's id."""
    rng = np.random.default_rng(31)
    cfg = config()
    q = cfg.acceleration_noise**2
    dt = 0.1
    truth = simulate_target(rng, 50, dt, q, 1.0)
    trackers = [KCFTracker(name, cfg) for name in ROBOTS]
    r = random_spd2(rng, 0.1)
    ref = None
    for k, x_true in enumerate(truth):
        z = measure(rng, x_true[:2], r)
        step_team(trackers, k * dt, {"alpha": [Detection("person", z, r)]})
        if ref is None:
            ref = ReferenceKF(*initial(z, r, cfg.initial_speed_sigma), q)
        else:
            ref.predict(dt)
            ref.update([z], [r])
        # alpha's track is confirmed at frame 0; the others adopt it from its first exchange (frame 1)
        for tracker in trackers if k >= 1 else trackers[:1]:
            track, state, cov = only_track(tracker)
            assert track.id == "alpha.0"
            np.testing.assert_allclose(state, ref.x, **EXACT, err_msg=f"{tracker.robot}, frame {k}")
            np.testing.assert_allclose(cov, ref.p, **EXACT, err_msg=f"{tracker.robot}, frame {k}")
        if k == 0:
            assert trackers[1].confirmed_tracks() == () and trackers[2].confirmed_tracks() == ()
    # the shared information really moved the non-observers: they follow the target
    for tracker in trackers:
        _, state, _ = only_track(tracker)
        assert np.linalg.norm(state[:2] - truth[-1][:2]) < 0.3


# --------------------------------------------------------------------------------------------- consistency


def run_nees(acceleration_noise_filter: float, runs: int, frames: int, seed: int) -> np.ndarray:
    """(runs, frames) NEES of a single-robot tracker on simulated CV targets (true sigma_a = 0.7)."""
    rng = np.random.default_rng(seed)
    q_true = 0.7**2
    cfg = config(acceleration_noise=acceleration_noise_filter, initial_speed_sigma=1.0)
    dt = 0.1
    r = np.array([[0.04, 0.01], [0.01, 0.09]])
    nees = np.zeros((runs, frames))
    for run in range(runs):
        truth = simulate_target(rng, frames, dt, q_true, 1.0)
        tracker = KCFTracker("alpha", cfg)
        for k, x_true in enumerate(truth):
            z = measure(rng, x_true[:2], r)
            tracker.begin_frame(k * dt, IDENTITY, ZERO3, [Detection("person", z, r)])
            tracker.fuse([])
            _, state, cov = only_track(tracker)
            err = state - x_true
            nees[run, k] = err @ np.linalg.solve(cov, err)
    return nees


def test_track_nees_is_chi_square_with_matched_noise():
    runs, frames = 40, 60
    nees = run_nees(0.7, runs, frames, seed=123)
    lower, upper = chi2.ppf([0.025, 0.975], 4 * runs) / runs  # average NEES over M runs at one time
    average = nees.mean(axis=0)  # (frames,)
    # the time-averaged NEES: its spread is smaller than one time step's, so this is the looser check
    assert lower <= average.mean() <= upper, (average.mean(), lower, upper)
    # and step by step: about 95 % of the steps lie inside the interval (steps are correlated: allow 85 %)
    inside = np.mean((average >= lower) & (average <= upper))
    assert inside >= 0.85, inside


def test_track_nees_detects_underestimated_process_noise():
    """The same check fails for a filter whose process noise is 5x too small: the test has power."""
    runs, frames = 40, 60
    nees = run_nees(0.14, runs, frames, seed=123)
    upper = chi2.ppf(0.975, 4 * runs) / runs
    assert nees.mean(axis=0).mean() > upper


def test_team_in_different_local_frames_equals_centralised_kalman_filter():
    """The same as the shared-first-detection case, but each robot's local frame is placed differently in the
    world (B_i) and the robots move with exact odometry: exchanges go tail to tail with the exact
    T_i^j = inv(B_j) B_i, and every robot's estimate is the centralised (world-frame) one mapped by inv(B_i).
    The CV model is isotropic, so prediction commutes with the rigid frame change."""
    rng = np.random.default_rng(1234)
    cfg = config()
    q = cfg.acceleration_noise**2
    dt = 0.1
    truth = simulate_target(rng, 40, dt, q, 1.0)
    placements = {
        "alpha": gtsam.Pose2(0.0, 0.0, 0.0),
        "bravo": gtsam.Pose2(5.0, -3.0, 1.1),
        "charlie": gtsam.Pose2(-2.0, 4.0, -2.5),
    }
    trackers = [KCFTracker(name, cfg) for name in ROBOTS]
    noise_world = {name: random_spd2(rng, s) for name, s in zip(ROBOTS, (0.05, 0.1, 0.2), strict=True)}
    ref = None
    for k, x_true in enumerate(truth):
        stamp = k * dt
        odometry = {
            n: gtsam.Pose2(0.3 * stamp * (i + 1), -0.2 * stamp, 0.4 * stamp * (i - 1)) for i, n in enumerate(ROBOTS)
        }
        if k == 0:
            z0 = measure(rng, x_true[:2], noise_world["alpha"])
            zs = dict.fromkeys(ROBOTS, z0)
            rs = dict.fromkeys(ROBOTS, noise_world["alpha"])
            ref = ReferenceKF(*initial(z0, noise_world["alpha"], cfg.initial_speed_sigma), q)
        else:
            zs = {n: measure(rng, x_true[:2], noise_world[n]) for n in ROBOTS}
            rs = noise_world
            ref.predict(dt)
            ref.update([zs[n] for n in ROBOTS], [rs[n] for n in ROBOTS])
        for t in trackers:
            world_t_body = placements[t.robot].compose(odometry[t.robot])
            rot = world_t_body.rotation().matrix()
            z_body = world_t_body.transformTo(zs[t.robot])
            r_body = rot.T @ rs[t.robot] @ rot
            t.begin_frame(stamp, odometry[t.robot], ZERO3, [Detection("person", z_body, r_body)])
        inbox = {t.robot: [] for t in trackers}
        for t in trackers:
            for other in trackers:
                if other is not t:
                    t_ij = placements[other.robot].between(placements[t.robot])
                    inbox[other.robot].append(t.exchange_for(other.robot, t_ij, ZERO3))
        for t in trackers:
            t.fuse(inbox[t.robot])
        for t in trackers:
            local_t_world = placements[t.robot].inverse()
            rot = local_t_world.rotation().matrix()
            j4 = np.zeros((4, 4))
            j4[:2, :2] = j4[2:, 2:] = rot
            expected_x = np.concatenate([local_t_world.transformFrom(ref.x[:2]), rot @ ref.x[2:]])
            _, state, cov = only_track(t)
            np.testing.assert_allclose(state, expected_x, **EXACT, err_msg=f"{t.robot}, frame {k}")
            np.testing.assert_allclose(cov, j4 @ ref.p @ j4.T, **EXACT, err_msg=f"{t.robot}, frame {k}")
