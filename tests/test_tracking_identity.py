"""Keeping identities without appearance cues (issue 24): each mechanism in a scenario where it decides the
outcome, with the expected ids asserted.

* the observation-centric restart of a lost track on its return (:mod:`motlee_graph.tracking.identity`);
* the decaying velocity of lost tracks, which gives a returning person back their own id next to another
  lost track (:class:`motlee_graph.tracking.motion.DecayingVelocity`);
* the likelihood-ratio track score with online clutter statistics (:mod:`motlee_graph.tracking.scoring`):
  a burst of clutter does not confirm where clutter is dense, a person does, even where new tracks start
  below the drop bound;
* re-identification by likelihood ratio: a false alarm far from a lost track does not take it over;
* a crossing keeps both ids.
"""

from __future__ import annotations

import gtsam
import numpy as np

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker
from motlee_graph.tracking.motion import DecayingVelocity
from motlee_graph.tracking.scoring import DetectorStatistics

IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))
R = np.eye(2) * 0.05**2
DT = 0.1


def config(**overrides) -> TrackerConfig:
    base = dict(
        own_pose_uncertainty="none",
        coast_frames=10,
        kappa=300,
        gate_probability=0.999,
        acceleration_noise=1.0,
        initial_speed_sigma=1.0,
        report_max_coast_std=None,
        confirmation="score",
        reidentify_by="likelihood_ratio",
        lost_velocity_time=3.0,
        reacquire_velocity="gap",
    )
    base.update(overrides)
    return TrackerConfig(**base)


def frame(tracker, k, points):
    tracker.begin_frame(k * DT, IDENTITY, ZERO3, [Detection("person", np.asarray(p, float), R) for p in points])
    tracker.fuse([])


def reported(tracker) -> dict[str, np.ndarray]:
    return {track.id: np.asarray(track.position) for track in tracker.confirmed_tracks()}


def walker(start, velocity, k):
    return np.asarray(start, float) + np.asarray(velocity, float) * k * DT


# ------------------------------------------------------------------------------------ return after a gap


def test_return_restarts_with_the_velocity_over_the_gap():
    """OC-SORT's re-update: after 2.5 s unseen the track restarts with (z - p_seen) / tau, not at rest."""
    velocities = {}
    for mode in ("gap", "zero"):
        tracker = KCFTracker("alpha", config(reacquire_velocity=mode))
        for k in range(30):
            frame(tracker, k, [walker([0, 0], [1.0, 0.0], k)])
        for k in range(30, 55):
            frame(tracker, k, [])
        assert tracker.lost().tolist() == [True]
        frame(tracker, 55, [walker([0, 0], [1.0, 0.0], 55)])
        assert tracker.bank.ids == ["alpha.0"] and not tracker.lost()[0]  # re-acquired under its id
        velocities[mode] = tracker.bank.states[0, 2:].copy()
        for k in range(56, 60):
            frame(tracker, k, [walker([0, 0], [1.0, 0.0], k)])
        assert list(reported(tracker)) == ["alpha.0"]
    np.testing.assert_allclose(velocities["gap"], [1.0, 0.0], atol=0.05)
    np.testing.assert_allclose(velocities["zero"], [0.0, 0.0])


def test_returning_person_keeps_their_id_next_to_another_lost_track():
    """A walks along x and leaves the view at x = 3; B stands at (6, 1) and leaves it too. A comes back at
    (6, 0): nearer B's lost track than where A was lost, but where A was heading. The decaying velocity
    gives A its own id; a lost track that stays put (the random walk) gives A B's."""
    ids = {}
    for theta in (3.0, None):
        tracker = KCFTracker("alpha", config(lost_velocity_time=theta, lost_diffusion=1.0))
        for k in range(30):
            frame(tracker, k, [walker([0, 0], [1.0, 0.0], k), [6.0, 1.0]])
        assert sorted(reported(tracker)) == ["alpha.0", "alpha.1"]
        a_id = min(reported(tracker), key=lambda i: reported(tracker)[i][1])
        for k in range(30, 60):
            frame(tracker, k, [])
        assert tracker.lost().all()
        for k in range(60, 66):
            frame(tracker, k, [walker([0, 0], [1.0, 0.0], k)])
        (returned,) = reported(tracker)
        ids[theta] = (returned, a_id)
    assert ids[3.0][0] == ids[3.0][1]  # A's own id
    assert ids[None][0] != ids[None][1]  # B's id: the switch the decaying velocity prevents


# ------------------------------------------------------------------------------------ clutter


def _clutter(rng, n):
    """``n`` false alarms uniform in a 90 deg sector out to 8 m ahead of the robot."""
    r = 8.0 * np.sqrt(rng.uniform(size=n))
    bearing = rng.uniform(-np.pi / 4, np.pi / 4, size=n)
    return list(np.stack([r * np.cos(bearing), r * np.sin(bearing)], axis=1))


def test_a_burst_of_clutter_does_not_confirm_where_clutter_is_dense_and_a_person_does():
    """After 20 s of 4 false alarms a frame (the clutter density is learnt), a burst of five detections
    jittering 0.25 m around one spot confirms nothing; a person walking past is confirmed. With a fixed
    ``confirm_hits`` the burst becomes a track (and so do some of the false alarms before it)."""
    outcomes = {}
    for confirmation in ("score", "hits"):
        rng = np.random.default_rng(3)
        tracker = KCFTracker("alpha", config(confirmation=confirmation, confirm_hits=3, tentative_kappa=3))
        k = 0
        for k in range(200):
            frame(tracker, k, _clutter(rng, 4))
        if confirmation == "score":
            assert reported(tracker) == {}
        burst = [np.array([4.0, 1.0]) + rng.normal(scale=0.25, size=2) for _ in range(5)]
        seen = set()
        for j, point in enumerate(burst):
            frame(tracker, 200 + j, [point])
            seen |= {i for i, p in reported(tracker).items() if np.hypot(*(p - [4.0, 1.0])) < 1.0}
        for j in range(30):
            frame(tracker, 205 + j, [walker([2.0, -2.0], [0.0, 1.0], j)])
        outcomes[confirmation] = (seen, set(reported(tracker)))
    burst_ids, person_ids = outcomes["score"]
    assert burst_ids == set() and len(person_ids) == 1
    assert outcomes["hits"][0]  # the fixed count confirms the burst


def test_a_person_is_confirmed_although_new_tracks_start_below_the_drop_bound():
    """Ten false alarms a frame and no person for 30 s: the learnt odds of a new target against a false alarm
    put a new track's start score below Wald's lower bound (an absolute bound would drop every new track at
    once, the trap of a real detector). The drop is a fall from the track's best score, so a person walking
    into view is still confirmed within a second, and the false alarms are not."""
    rng = np.random.default_rng(11)
    tracker = KCFTracker("alpha", config())
    for k in range(300):
        frame(tracker, k, _clutter(rng, 10))
    assert reported(tracker) == {}
    assert tracker.scorer.start_score() < tracker.scorer.drop_at
    for j in range(10):
        frame(tracker, 300 + j, [walker([2.0, -2.0], [0.0, 1.0], j), *_clutter(rng, 10)])
    person = [p for p in reported(tracker).values() if np.hypot(*(p - walker([2.0, -2.0], [0.0, 1.0], 9))) < 0.5]
    assert len(person) == 1 and len(reported(tracker)) == 1


def test_detector_statistics_estimate_clutter_density_and_detection_probability():
    stats = DetectorStatistics(memory=100.0)
    rng = np.random.default_rng(0)
    for _ in range(500):
        stats.sense(np.array(_clutter(rng, 3)))
        stats.count(trials=10, detected=8, clutter=3)
    area = 0.5 * (np.pi / 2) * 8.0**2  # the sector the false alarms fill
    np.testing.assert_allclose(stats.area, area, rtol=0.1)
    np.testing.assert_allclose(stats.clutter_density, 3.0 / area, rtol=0.1)
    np.testing.assert_allclose(stats.detection_probability, 0.8, atol=0.01)


def test_a_false_alarm_far_from_a_lost_track_does_not_take_it_over():
    """In dense clutter, a detection 2.5 m from a track lost 1 s ago is inside its chi-square gate but less
    likely its return than a false alarm: with the likelihood ratio the track stays lost (and keeps its id
    for its owner); with the gate alone it is restarted there."""
    restarted = {}
    for rule in ("likelihood_ratio", "gate"):
        rng = np.random.default_rng(5)
        tracker = KCFTracker("alpha", config(reidentify_by=rule))
        for k in range(100):
            frame(tracker, k, [*_clutter(rng, 3), [3.0, 0.0]])
        (person,) = reported(tracker)
        for k in range(100, 120):
            frame(tracker, k, [])
        row = tracker.bank.ids.index(person)
        assert tracker.lost()[row]
        frame(tracker, 120, [[3.0, 2.5]])
        row = tracker.bank.ids.index(person)
        restarted[rule] = not tracker.lost()[row]
    assert restarted == {"likelihood_ratio": False, "gate": True}


# ------------------------------------------------------------------------------------ crossing


def test_a_crossing_keeps_both_ids():
    tracker = KCFTracker("alpha", config())
    for k in range(30):
        frame(tracker, k, [walker([0, -1.5], [1.0, 1.0], k), walker([0, 1.5], [1.0, -1.0], k)])
        if k == 5:
            first = {i: p[1] < 0 for i, p in reported(tracker).items()}  # which id is the one starting below
    last = {i: p[1] > 0 for i, p in reported(tracker).items()}  # below then above
    assert len(first) == 2 and first == last


# ------------------------------------------------------------------------------------ model


def test_decaying_velocity_keeps_a_covariance_and_composes_over_steps():
    model = DecayingVelocity(3.0, 1.0)
    x = np.array([[0.0, 0.0, 1.0, 0.0]])
    p = np.eye(4)[None] * 0.01
    x1, p1 = model.predict(x, p, 1.0)
    xs, ps = x, p
    for _ in range(10):
        xs, ps = model.predict(xs, ps, 0.1)
    np.testing.assert_allclose(xs, x1, atol=1e-12)
    np.testing.assert_allclose(ps, p1, atol=1e-12)
    np.testing.assert_allclose(x1[0, 0], 3.0 * (1 - np.exp(-1 / 3)))
    assert np.all(np.linalg.eigvalsh(p1[0]) > 0)


# ------------------------------------------------------------------------------------ team-level identity


def test_robots_that_tracked_a_person_apart_converge_on_one_id_with_id_convergence_always():
    """alpha and beta each confirm a walker under their own id before they exchange anything (as when their
    alignment is not trusted yet); once they exchange, "always" renames beta's track to the smaller id,
    alpha's, on both robots' reports; "tentative" leaves the established ids apart (mapped, not renamed)."""
    names = {}
    for mode in ("always", "tentative"):
        trackers = {n: KCFTracker(n, config(confirmation="hits", id_convergence=mode)) for n in ("alpha", "beta")}
        for k in range(40):
            point = walker([0.0, 0.0], [0.5, 0.2], k)
            for tracker in trackers.values():
                tracker.begin_frame(k * DT, IDENTITY, ZERO3, [Detection("person", point, R)])
            if k < 10:
                for tracker in trackers.values():
                    tracker.fuse([])
                continue
            alpha, beta = trackers["alpha"], trackers["beta"]
            to_beta, to_alpha = alpha.exchange_for("beta", IDENTITY, None), beta.exchange_for("alpha", IDENTITY, None)
            alpha.fuse([to_alpha])
            beta.fuse([to_beta])
            if k == 10:
                assert list(reported(alpha)) == ["alpha.0"]
        names[mode] = (list(reported(trackers["alpha"])), list(reported(trackers["beta"])))
    assert names["always"] == (["alpha.0"], ["alpha.0"])
    assert names["tentative"] == (["alpha.0"], ["beta.0"])


# ------------------------------------------------------------------------------------ lost tracks accounted for


def _bank_with(states, covariances, existence):
    from motlee_graph.tracking.bank import TrackBank

    bank = TrackBank()
    n = len(states)
    bank.append(
        [f"t{i}" for i in range(n)],
        np.asarray(states, float),
        np.asarray(covariances, float),
        hits=np.ones(n),
        staleness=np.zeros(n),
        confirmed=np.ones(n, dtype=bool),
        established=np.ones(n, dtype=bool),
        created=0.0,
    )
    bank.existence[:] = existence
    return bank


def test_return_posteriors_weigh_each_lost_track_by_the_chance_its_object_is_unaccounted_for():
    """pi_nt = e_t l_nt / (sum_t' e_t' l_nt' + l_0), with l the 4-D state likelihoods, against scipy; and the
    accounting multiplies each lost track's e_t by (1 - pi_nt)."""
    from scipy.stats import multivariate_normal

    from motlee_graph.tracking.reidentification import ReturnModel, account_for_newcomers, return_posteriors

    new_state = [0.0, 0.0, 1.0, 0.0]
    lost_states = [[0.5, 0.2, 0.6, 0.1], [-0.4, 0.6, 0.0, 0.0]]
    covariances = [np.diag([0.1, 0.1, 0.3, 0.3]), np.diag([0.8, 0.8, 0.4, 0.4]), np.diag([1.0, 1.0, 0.5, 0.5])]
    existence = [1.0, 0.6, 0.9]
    p_d, births, speed = 0.8, 0.002, 1.0
    bank = _bank_with([new_state, *lost_states], covariances, existence)
    new, old, posterior = return_posteriors(
        bank, np.array([0]), np.array([1, 2]), ReturnModel(100.0, p_d, births, speed)
    )
    assert new.tolist() == [0, 0] and sorted(old.tolist()) == [1, 2]
    weights = {
        t: existence[t]
        * p_d
        * multivariate_normal.pdf(np.subtract(new_state, lost_states[t - 1]), cov=covariances[0] + covariances[t])
        for t in (1, 2)
    }
    l_new = births * multivariate_normal.pdf(new_state[2:], cov=covariances[0][2:, 2:] + np.eye(2) * speed**2)
    expected = {t: w / (sum(weights.values()) + l_new) for t, w in weights.items()}
    for t, pi in zip(old.tolist(), posterior, strict=True):
        np.testing.assert_allclose(pi, expected[t], rtol=1e-10)
    account_for_newcomers(bank, np.array([0]), np.array([1, 2]), ReturnModel(100.0, p_d, births, speed))
    np.testing.assert_allclose(bank.existence, [1.0, 0.6 * (1 - expected[1]), 0.9 * (1 - expected[2])], rtol=1e-10)
