"""Distributed track management of :class:`KCFTracker` (after Casao et al.): confirmation, team-unique ids,
track-to-track association, adoption, duplicate merging, deletion, coasting, loss and re-identification.

Every config value a test depends on is set explicitly, so that retuning the defaults does not change what
these tests check.
"""

from __future__ import annotations

import gtsam
import numpy as np

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker
from motlee_graph.tracking.exchange import unambiguous
from motlee_graph.tracking.gating import nearest_other_distance
from motlee_graph.tracking.management import change_rules, frame_rules, lose, lost_rows

IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))
R = np.eye(2) * 0.05**2
DT = 0.1


def config(**overrides) -> TrackerConfig:
    base = dict(
        own_pose_uncertainty="none",
        confirm_hits=3,
        tentative_kappa=3,
        confirmation="hits",  # these tests count hits (the track score has its own tests)
        frame_counts="fixed",  # ... and frames as given (the detector-scaled counts have their own tests)
        coast_frames=10,
        kappa=50,
        gate_probability=0.999,
        track_gate_probability=0.999,
        acceleration_noise=0.5,
        initial_speed_sigma=1.0,
        merge_distance=0.3,
        merge_gate_probability=0.9,
        merge_frames=5,
        lost_diffusion=1.0,
        max_position_std=3.0,
        consensus=True,
        report_max_coast_std=None,  # these tests read coasting tracks too
    )
    base.update(overrides)
    return TrackerConfig(**base)


def det(point, cov=R):
    return Detection("person", np.asarray(point, dtype=float), np.asarray(cov, dtype=float))


def solo_frame(tracker, k, points):
    tracker.begin_frame(k * DT, IDENTITY, ZERO3, [det(p) for p in points])
    tracker.fuse([])


def solo_frame_with(tracker, k, detection):
    tracker.begin_frame(k * DT, IDENTITY, ZERO3, [detection])
    tracker.fuse([])


def team_frame(trackers, k, detections, alignments=None, *, coupled=True, provisional=None):
    """One frame; ``alignments[(i, j)]`` is T_i^j (identity when missing), exact. ``coupled`` False: nobody
    couples (as before the first check); ``provisional[name]`` are the senders whose rows ``name`` may show."""
    alignments = alignments or {}
    provisional = provisional or {}
    for t in trackers:
        t.begin_frame(k * DT, IDENTITY, ZERO3, [det(p) for p in detections.get(t.robot, ())])
    inbox = {t.robot: [] for t in trackers}
    for t in trackers:
        for other in trackers:
            if other is not t:
                transform = alignments.get((t.robot, other.robot), IDENTITY)
                inbox[other.robot].append(t.exchange_for(other.robot, transform, ZERO3, coupled=coupled))
    for t in trackers:
        t.fuse(inbox[t.robot], provisional_from=provisional.get(t.robot, ()))


def walker(start, velocity, k):
    return np.asarray(start, float) + np.asarray(velocity, float) * k * DT


def reported_ids(tracker) -> list[str]:
    return sorted(track.id for track in tracker.confirmed_tracks())


# --------------------------------------------------------------------------------------------- confirmation


def test_track_is_confirmed_after_confirm_hits_frames():
    tracker = KCFTracker("alpha", config(confirm_hits=3))
    for k in range(2):
        solo_frame(tracker, k, [[1.0, 2.0]])
        assert reported_ids(tracker) == []  # tentative: not reported
        assert tracker.bank.hits.tolist() == [k + 1]
    solo_frame(tracker, 2, [[1.0, 2.0]])
    assert reported_ids(tracker) == ["alpha.0"]


def test_confirmation_counts_frames_not_consecutive_detections_and_tentative_tracks_die():
    tracker = KCFTracker("alpha", config(confirm_hits=3, tentative_kappa=3))
    solo_frame(tracker, 0, [[1.0, 2.0]])
    solo_frame(tracker, 1, [])  # a miss: staleness 1, still tentative
    solo_frame(tracker, 2, [[1.0, 2.0]])
    solo_frame(tracker, 3, [[1.0, 2.0]])
    assert reported_ids(tracker) == ["alpha.0"]  # three frames with a hit, with a gap
    # a tentative track nobody observes for tentative_kappa frames is deleted
    solo_frame(tracker, 4, [[1.0, 2.0], [5.0, 5.0]])
    assert len(tracker.bank) == 2
    for k in range(5, 5 + 2):
        solo_frame(tracker, k, [[1.0, 2.0]])
        assert "alpha.1" in tracker.bank.ids
    solo_frame(tracker, 7, [[1.0, 2.0]])
    assert tracker.bank.ids == ["alpha.0"]


def test_neighbour_observations_count_as_hits():
    """Alpha saw the object once; bravo's observations of it (mapped onto alpha's track) confirm it."""
    cfg = config(confirm_hits=3)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    team_frame(team, 0, {"alpha": [[1.0, 2.0]], "bravo": [[1.0, 2.0]]})
    team_frame(team, 1, {"bravo": [[1.0, 2.0]]})
    assert reported_ids(team[0]) == []
    team_frame(team, 2, {"bravo": [[1.0, 2.0]]})
    assert reported_ids(team[0]) == ["alpha.0"]
    assert team[0].bank.hits.tolist() == [3]


# --------------------------------------------------------------------------------------------- ids


def test_ids_are_unique_across_the_team():
    cfg = config(confirm_hits=1)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg), KCFTracker("charlie", cfg, id_prefix="c7")]
    objects = {"alpha": [[0.0, 0.0], [5.0, 0.0]], "bravo": [[0.0, 9.0]], "charlie": [[-6.0, -6.0]]}
    for k in range(4):
        team_frame(team, k, objects)
    expected = ["alpha.0", "alpha.1", "bravo.0", "c7.0"]
    for t in team:
        assert reported_ids(t) == expected  # each robot reports every object once, under one team-wide id
    # a later new object gets the next number of the robot that saw it
    objects["alpha"] = [*objects["alpha"], [10.0, 10.0]]
    team_frame(team, 4, objects)
    assert "alpha.2" in team[0].bank.ids


def test_tentative_tracks_converge_on_the_smaller_id():
    """Both robots start a tentative track of one object; mapped to each other they take the smaller id,
    so the team reports it under one id."""
    cfg = config(confirm_hits=3)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(5):
        team_frame(team, k, {"alpha": [[2.0, 1.0]], "bravo": [[2.02, 0.99]]})
    assert reported_ids(team[0]) == reported_ids(team[1]) == ["alpha.0"]
    assert len(team[0].bank) == len(team[1].bank) == 1


# --------------------------------------------------------------------------------------------- association


def test_track_to_track_association_maps_foreign_ids_instead_of_duplicating():
    """Both robots confirm their own track of one object at once (different ids); each maps the other's id
    onto its local track and keeps a single track."""
    cfg = config(confirm_hits=1)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(12):
        team_frame(team, k, {"alpha": [[2.0 + 0.1 * k, 1.0]], "bravo": [[2.01 + 0.1 * k, 1.02]]})
        assert len(team[0].bank) == len(team[1].bank) == 1
    assert team[0].mappings == {("bravo", "bravo.0"): "alpha.0"}
    assert team[1].mappings == {("alpha", "alpha.0"): "bravo.0"}
    # the neighbour's information was fused: the position is more certain than from one robot's detections
    solo = KCFTracker("solo", cfg)
    for k in range(12):
        solo_frame(solo, k, [[2.0 + 0.1 * k, 1.0]])
    assert np.trace(team[0].bank.covariances[0, :2, :2]) < 0.7 * np.trace(solo.bank.covariances[0, :2, :2])


def test_neighbour_only_track_is_adopted_with_the_neighbours_id_in_the_local_frame():
    """Only alpha sees the object; bravo adopts it under alpha's id, mapped into bravo's frame by T_a^b."""
    cfg = config(confirm_hits=2)
    t_ab = gtsam.Pose2(3.0, -1.0, 0.7)
    alignments = {("alpha", "bravo"): t_ab, ("bravo", "alpha"): t_ab.inverse()}
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(3):
        team_frame(team, k, {"alpha": [[1.0 + 0.1 * k, 2.0]]}, alignments)
    assert reported_ids(team[0]) == ["alpha.0"]
    assert reported_ids(team[1]) == ["alpha.0"]
    (a,) = team[0].confirmed_tracks()
    (b,) = team[1].confirmed_tracks()
    np.testing.assert_allclose(b.position, t_ab.transformFrom(a.position), atol=1e-9)
    np.testing.assert_allclose(b.velocity, t_ab.rotation().rotate(a.velocity), atol=1e-9)
    # a tentative track of a neighbour is not adopted (alpha.0 was confirmed only at frame 1)
    fresh = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    team_frame(fresh, 0, {"alpha": [[1.0, 2.0]]})
    team_frame(fresh, 1, {"alpha": [[1.0, 2.0]]})
    assert len(fresh[1].bank) == 0


def test_duplicates_are_merged_after_merge_frames():
    """Two tracks started on one object (two detections in the first frame); afterwards only one is measured.
    They stay on top of each other and are merged after merge_frames frames, keeping the measured one."""
    cfg = config(confirm_hits=1, merge_frames=5, merge_distance=0.3, coast_frames=10)
    tracker = KCFTracker("alpha", cfg)
    solo_frame(tracker, 0, [[0.0, 0.0], [0.1, 0.0]])
    assert tracker.bank.ids == ["alpha.0", "alpha.1"]  # measured together: distinct, never merged then
    for k in range(1, cfg.merge_frames):
        solo_frame(tracker, k, [[0.02, 0.0]])
        assert len(tracker.bank) == 2, k
    solo_frame(tracker, cfg.merge_frames, [[0.02, 0.0]])
    assert len(tracker.bank) == 1
    survivor = tracker.bank.ids[0]
    assert survivor == "alpha.0"  # the one that kept getting the measurement (more hits)
    assert tracker.bank.hits[0] == cfg.merge_frames + 1


def test_tracks_measured_in_the_same_frame_are_never_merged():
    cfg = config(confirm_hits=1, merge_frames=3, merge_distance=0.5)
    tracker = KCFTracker("alpha", cfg)
    for k in range(10):
        solo_frame(tracker, k, [[0.0, 0.0], [0.2, 0.0]])
    assert len(tracker.bank) == 2


# --------------------------------------------------------------------------------------------- lifetime


def test_established_track_is_deleted_after_kappa_frames_unobserved_by_anyone():
    cfg = config(confirm_hits=1, coast_frames=3, kappa=8)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    k = 0
    for k in range(3):
        team_frame(team, k, {"alpha": [[1.0, 1.0]], "bravo": [[1.0, 1.0]]})
    # alpha stops seeing it; bravo's observations keep alpha's track fresh (longer than kappa frames)
    for k in range(3, 3 + 2 * cfg.kappa):
        team_frame(team, k, {"bravo": [[1.0, 1.0]]})
        assert reported_ids(team[0]) == ["alpha.0"]
        assert team[0].bank.staleness.tolist() == [0]
    # now nobody sees it: both robots keep it (coasting, then lost) until kappa frames have passed
    last = k
    for m in range(1, cfg.kappa):
        team_frame(team, last + m, {})
        for t in team:
            assert len(t.bank) == 1, (t.robot, m)
            assert t.bank.staleness.tolist() == [m]
            assert (len(t.confirmed_tracks()) == 1) == (m < cfg.coast_frames)
    team_frame(team, last + cfg.kappa, {})
    assert len(team[0].bank) == len(team[1].bank) == 0


def test_coasting_track_is_reported_until_coast_frames_then_lost_and_reidentified():
    cfg = config(  # the random walk of a lost track (lost_velocity_time None)
        confirm_hits=2, coast_frames=5, kappa=100, lost_velocity_time=None, lost_diffusion=1.0
    )
    tracker = KCFTracker("alpha", cfg)
    velocity = np.array([0.5, 0.0])
    for k in range(20):
        solo_frame(tracker, k, [velocity * k * DT])
    assert reported_ids(tracker) == ["alpha.0"]
    # it disappears: reported while it coasts (staleness 1 .. coast_frames - 1), then lost
    for m in range(1, cfg.coast_frames):
        solo_frame(tracker, 19 + m, [])
        assert reported_ids(tracker) == ["alpha.0"], m
    solo_frame(tracker, 19 + cfg.coast_frames, [])
    assert reported_ids(tracker) == []
    assert tracker.bank.ids == ["alpha.0"]  # kept for re-identification
    assert tracker.lost().tolist() == [True]
    np.testing.assert_array_equal(tracker.bank.states[0, 2:], 0.0)  # velocity forgotten
    lost_position = tracker.bank.states[0, :2].copy()
    for m in range(cfg.coast_frames + 1, cfg.coast_frames + 6):
        solo_frame(tracker, 19 + m, [])
        np.testing.assert_allclose(tracker.bank.states[0, :2], lost_position)  # a lost track stays put
        assert reported_ids(tracker) == []
    # it reappears nearby: re-acquired under its old id, reported again once confirmed again
    k = 19 + cfg.coast_frames + 6
    back = lost_position + np.array([0.4, 0.2])
    solo_frame(tracker, k, [back])
    assert tracker.bank.ids == ["alpha.0"]
    assert reported_ids(tracker) == []  # must be confirmed again (confirm_hits = 2)
    solo_frame(tracker, k + 1, [back])
    assert reported_ids(tracker) == ["alpha.0"]
    (track,) = tracker.confirmed_tracks()
    np.testing.assert_allclose(track.position, back, atol=0.05)


def test_coasting_track_too_uncertain_to_report_is_kept_and_reported_again_when_measured():
    """report_max_coast_std: a coasting track whose position variance has grown by more than the limit
    squared since its last measured update is withheld (not claimed as an object), but it keeps its id and is
    reported again as soon as it is measured."""
    cfg = config(confirm_hits=2, coast_frames=30, kappa=100, acceleration_noise=1.0, report_max_coast_std=0.3)
    tracker = KCFTracker("alpha", cfg)
    for k in range(20):
        solo_frame(tracker, k, [[0.05 * k, 0.0]])
    assert reported_ids(tracker) == ["alpha.0"]
    cov = tracker.bank.covariances[0]
    updated = max(cov[0, 0], cov[1, 1])
    growth, reported = [], []
    for m in range(1, 25):
        solo_frame(tracker, 19 + m, [])
        cov = tracker.bank.covariances[0]
        growth.append(max(cov[0, 0], cov[1, 1]) - updated)
        reported.append(reported_ids(tracker) == ["alpha.0"])
    growth, reported = np.array(growth), np.array(reported)
    assert reported[0] and not reported[-1]  # the limit was crossed while coasting (before coast_frames)
    np.testing.assert_array_equal(reported, growth <= 0.3**2)
    assert tracker.bank.ids == ["alpha.0"] and not tracker.lost().any()
    solo_frame(tracker, 44, [tracker.bank.states[0, :2]])
    assert reported_ids(tracker) == ["alpha.0"]


def test_a_measured_track_is_reported_however_uncertain_its_measurements():
    """The limit is on coasting, not on the sigma itself: a track measured every frame with 0.5 m noise
    (like one seen only through an uncertain alignment) stays reported."""
    cfg = config(confirm_hits=2, coast_frames=30, kappa=100, report_max_coast_std=0.2)
    tracker = KCFTracker("alpha", cfg)
    rng = np.random.default_rng(3)
    for k in range(30):
        solo_frame_with(tracker, k, det([0.1 * k + rng.normal(0, 0.5), rng.normal(0, 0.5)], np.eye(2) * 0.25))
    cov = tracker.bank.covariances[0]
    assert np.sqrt(max(cov[0, 0], cov[1, 1])) > 0.2
    assert reported_ids(tracker) == ["alpha.0"]


def test_frame_counts_scale_with_a_detector_that_reports_what_is_in_view_rarely():
    """P_D >= p_0 = 0.5 keeps the configured counts; below, both grow by ln(1 - p_0) / ln(1 - P_D), so that a
    visible object is lost as rarely as at p_0 (0.5^10 = 0.2^31.06 = 9.8e-4); coasting is bounded by kappa."""
    cfg = config(frame_counts="detector", coast_frames=10, tentative_kappa=3, kappa=50, report_max_coast_std=0.2)
    assert frame_rules(cfg, 0.5) is cfg and frame_rules(cfg, 0.9) is cfg
    rules = frame_rules(cfg, 0.2)
    assert (rules.coast_frames, rules.tentative_kappa) == (32, 10)
    assert 0.5**10 >= 0.8**rules.coast_frames and 0.5**3 >= 0.8**rules.tentative_kappa
    assert 0.5**10 < 0.8 ** (rules.coast_frames - 2)  # and not much longer than that
    factor = np.log(0.5) / np.log(0.8)
    np.testing.assert_allclose(rules.report_max_coast_std, cfg.report_max_coast_std * factor)
    assert frame_rules(cfg, 0.05).coast_frames == cfg.kappa


def test_changed_frame_counts_keep_lost_tracks_lost_and_lose_the_newly_overdue():
    tracker = KCFTracker("alpha", config(confirm_hits=1, coast_frames=10))
    for k in range(3):
        solo_frame(tracker, k, [[1.0, 1.0], [-1.0, 2.0]])
    bank = tracker.bank
    bank.staleness[:] = (12, 7)  # the first is lost at coast_frames 10, the second coasts
    bank.states[:, 2:] = 0.3
    lose(bank, np.array([True, False]), 1.0)
    change_rules(bank, config(coast_frames=10), config(coast_frames=30))
    assert lost_rows(bank, 30).tolist() == [True, False] and bank.staleness.tolist() == [30, 7]
    change_rules(bank, config(coast_frames=30), config(coast_frames=5))
    assert lost_rows(bank, 5).tolist() == [True, True]
    assert not bank.confirmed[1] and bank.hits[1] == 0  # lost as lose() does it: confirmed again on return


def test_a_detector_reporting_a_third_of_the_frames_keeps_its_track_with_scaled_counts():
    """An object in view, reported in a random third of the frames: the visible P_D is estimated near 1/3. With
    the configured counts (coast_frames 3: lost after 3 misses in a row, 30 % of the time) the track is often
    lost and must be confirmed again; scaled to the detector (coast_frames 5-6) it is reported far longer."""
    shown = {}
    for mode in ("fixed", "detector"):
        rng = np.random.default_rng(1)
        tracker = KCFTracker("alpha", config(frame_counts=mode, confirm_hits=2, coast_frames=3, tentative_kappa=3))
        reports = []
        for k in range(900):
            far = [[6.0, 1.0]] if k == 0 else []  # one detection further out on the same bearing: the range seen
            solo_frame(tracker, k, far + ([[3.0, 0.5]] if rng.random() < 1 / 3 else []))
            reports.append(bool(tracker.confirmed_tracks()))
        shown[mode] = np.mean(reports[-300:])
        np.testing.assert_allclose(tracker.scorer.statistics.visible_detection_probability, 1 / 3, atol=0.03)
        assert tracker.config.coast_frames == (3 if mode == "fixed" else 6) and tracker.base_config.coast_frames == 3
    assert shown["fixed"] < 0.6 and shown["detector"] > 0.8


def test_object_reappearing_far_from_a_lost_track_is_a_new_track():
    cfg = config(confirm_hits=1, coast_frames=3, kappa=100)
    tracker = KCFTracker("alpha", cfg)
    for k in range(5):
        solo_frame(tracker, k, [[0.0, 0.0]])
    for k in range(5, 9):
        solo_frame(tracker, k, [])
    assert tracker.lost().tolist() == [True]
    solo_frame(tracker, 9, [[20.0, 0.0]])
    assert tracker.bank.ids == ["alpha.0", "alpha.1"]
    assert reported_ids(tracker) == ["alpha.1"]


def test_lost_track_is_reidentified_by_the_team_when_one_robot_sees_it_again():
    """Bravo adopted alpha.0; both lose it; when alpha sees the object again nearby, both robots revive
    alpha.0 (bravo through alpha's exchange) instead of starting new tracks."""
    cfg = config(confirm_hits=2, coast_frames=4, kappa=100)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(6):
        team_frame(team, k, {"alpha": [[1.0, 1.0]]})
    assert reported_ids(team[1]) == ["alpha.0"]
    for k in range(6, 12):
        team_frame(team, k, {})
    for t in team:
        assert t.lost().tolist() == [True]
        assert reported_ids(t) == []
    for k in range(12, 15):
        team_frame(team, k, {"alpha": [[1.3, 0.9]]})
    for t in team:
        assert t.bank.ids == ["alpha.0"], t.robot
        assert reported_ids(t) == ["alpha.0"], t.robot
        np.testing.assert_allclose(t.confirmed_tracks()[0].position, [1.3, 0.9], atol=0.05)


def test_lost_tracks_whose_objects_newcomers_account_for_do_not_name_the_next_person_there():
    """A and B are lost side by side (alpha.0, alpha.1). Four people in turn appear between the two places and
    walk off: each may be A or B, so each starts a new id, and each lowers the chance that A's and B's objects
    are still unaccounted for (0.50, 0.26, 0.14, then below ``lost_existence_floor``). Somebody then appears
    where A was lost: with the floor, the leftovers are gone and they get a new id; without it, alpha.0 (A's
    id) names them."""
    names = {}
    for floor in (0.1, None):
        tracker = KCFTracker("alpha", config(confirm_hits=2, coast_frames=4, kappa=300, lost_existence_floor=floor))
        for k in range(6):
            solo_frame(tracker, k, [[1.0, 1.0], [1.0, 2.0]])
        for k in range(6, 16):
            solo_frame(tracker, k, [])
        assert tracker.lost().tolist() == [True, True]
        k, starts = 16, []
        for _ in range(4):
            starts.append(k)
            for _ in range(8):
                solo_frame(tracker, k, [walker([1.0, 1.5], [1.0, 0.0], k - s) for s in starts])
                k += 1
        assert reported_ids(tracker) == ["alpha.2", "alpha.3", "alpha.4", "alpha.5"]
        assert ("alpha.0" in tracker.bank.ids) == (floor is None)
        for _ in range(3):
            solo_frame(tracker, k, [[1.0, 1.0], *[walker([1.0, 1.5], [1.0, 0.0], k - s) for s in starts]])
            k += 1
        names[floor] = sorted(set(reported_ids(tracker)) - {"alpha.2", "alpha.3", "alpha.4", "alpha.5"})
    assert names == {0.1: ["alpha.6"], None: ["alpha.0"]}


def test_lost_track_position_uncertainty_is_a_random_walk():
    cfg = config(confirm_hits=1, coast_frames=3, kappa=100, lost_velocity_time=None, lost_diffusion=0.5)  # that model
    tracker = KCFTracker("alpha", cfg)
    for k in range(5):
        solo_frame(tracker, k, [[1.0, 1.0]])
    for k in range(5, 5 + cfg.coast_frames):
        solo_frame(tracker, k, [])
    assert tracker.lost().tolist() == [True]
    previous = tracker.bank.covariances[0].copy()
    for k in range(5 + cfg.coast_frames, 15 + cfg.coast_frames):
        solo_frame(tracker, k, [])
        grown = tracker.bank.covariances[0] - previous
        np.testing.assert_allclose(grown[:2, :2], np.eye(2) * cfg.lost_diffusion * DT, atol=1e-12)
        np.testing.assert_allclose(grown[2:, 2:], 0.0, atol=1e-12)  # velocity stays at initial_speed_sigma
        previous = tracker.bank.covariances[0].copy()
    np.testing.assert_allclose(previous[2:, 2:], np.eye(2) * cfg.initial_speed_sigma**2, atol=1e-12)


def test_co_visible_detections_become_dynamic_correspondences():
    """When alpha and bravo both measure one track in a frame, alpha records the pair (its measurement in its
    frame, bravo's in bravo's frame) for frame alignment: neighbor_point = T_a^b point."""
    cfg = config(confirm_hits=1)
    t_ab = gtsam.Pose2(1.5, 0.5, -0.4)
    alignments = {("alpha", "bravo"): t_ab, ("bravo", "alpha"): t_ab.inverse()}
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(4):
        p_alpha = np.array([2.0 + 0.1 * k, 1.0])
        team_frame(team, k, {"alpha": [p_alpha], "bravo": [t_ab.transformFrom(p_alpha)]}, alignments)
        pairs = team[0].correspondences
        if k == 0:
            assert pairs == []  # no track to pair on yet
            continue
        (pair,) = pairs
        assert pair.neighbor == "bravo" and pair.track_id == "alpha.0" and pair.stamp == k * DT
        np.testing.assert_allclose(pair.point, p_alpha, atol=1e-12)
        np.testing.assert_allclose(pair.neighbor_point, t_ab.transformFrom(p_alpha), atol=1e-12)
        np.testing.assert_allclose(pair.covariance, R, atol=1e-15)
        np.testing.assert_allclose(pair.neighbor_covariance, R, atol=1e-15)  # bravo's noise, bravo's frame
    team_frame(team, 4, {"alpha": [[2.4, 1.0]]}, alignments)
    assert team[0].correspondences == []  # bravo did not measure it this frame


def _correspondences_under(alignment_sigma: float, margin: float | None, people) -> list[str]:
    """Alpha and bravo (alignment exact, its stated translation sigma ``alignment_sigma`` [m]) both measure
    ``people`` for four frames; the track ids of alpha's co-visible correspondences in the last one."""
    cfg = config(confirm_hits=1, correspondence_margin=margin)
    covariance = np.diag([alignment_sigma**2, alignment_sigma**2, 1e-8])
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(4):
        points = [np.asarray(p, dtype=float) + np.array([0.1 * k, 0.0]) for p in people]
        for t in team:
            t.begin_frame(k * DT, IDENTITY, ZERO3, [det(p) for p in points])
        alpha, bravo = team
        to_alpha = bravo.exchange_for("alpha", IDENTITY, covariance, smoothed=True)
        to_bravo = alpha.exchange_for("bravo", IDENTITY, covariance, smoothed=True)
        alpha.fuse([to_alpha])
        bravo.fuse([to_bravo])
    return sorted(pair.track_id for pair in team[0].correspondences)


def test_co_visible_pairs_are_kept_only_where_the_alignment_cannot_confuse_them():
    """Two people 1 m apart and one 6 m away, all seen by both robots. Under a 0.05 m alignment sigma every
    pair is a correspondence; under 0.3 m (3 sigma beyond half the 1 m gap) the close two are not, the lone
    one still is; without a margin all are."""
    people = [[2.0, 1.0], [2.0, 2.0], [2.0, 8.0]]
    assert len(_correspondences_under(0.05, 3.0, people)) == 3
    assert _correspondences_under(0.3, 3.0, people) == ["alpha.2"]  # the lone one (tracks numbered in order)
    assert len(_correspondences_under(0.3, None, people)) == 3


def test_unambiguous_compares_margin_sigmas_with_half_the_nearest_gap():
    sigma = np.array([0.1, 0.1, 0.2, 1.0])
    own_gap = np.array([0.62, 0.62, 1.0, np.inf])
    neighbor_gap = np.array([np.inf, 0.5, 1.3, np.inf])
    np.testing.assert_array_equal(unambiguous(sigma, own_gap, neighbor_gap, 3.0), [True, False, False, True])


def test_nearest_other_distance_is_the_second_neighbour():
    points = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 1.0], [10.0, 10.0]])
    np.testing.assert_allclose(nearest_other_distance(points), [1.0, 3.0, 1.0, np.hypot(7.0, 10.0)])
    np.testing.assert_allclose(nearest_other_distance(points, points[[1]]), [3.0])
    assert nearest_other_distance(points[:1]).tolist() == [np.inf]


def test_object_reported_by_two_neighbours_under_different_ids_is_adopted_once():
    """Alpha and bravo each confirm their own track of one object (alpha.0, bravo.0); charlie sees nothing and
    adopts alpha's, then maps bravo's onto it by track-to-track association instead of adopting it too."""
    cfg = config(confirm_hits=1)
    team = [KCFTracker(name, cfg) for name in ("alpha", "bravo", "charlie")]
    for k in range(10):
        team_frame(team, k, {"alpha": [[1.0 + 0.1 * k, 1.0]], "bravo": [[1.02 + 0.1 * k, 0.99]]})
    charlie = team[2]
    assert charlie.bank.ids == ["alpha.0"]
    assert charlie.mappings == {("alpha", "alpha.0"): "alpha.0", ("bravo", "bravo.0"): "alpha.0"}


def test_the_tracker_marks_which_neighbour_detections_it_fused():
    """Alpha sees A, bravo sees B 3 m away. Once alpha has adopted bravo's track of B, bravo's detection is
    marked fused (alpha has decided it is B, not A); while bravo's row is not coupled, nothing of it is."""
    cfg = config(confirm_hits=1)
    team = [KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)]
    for k in range(3):
        team_frame(team, k, {"alpha": [[2.0, 1.0 + 0.1 * k]], "bravo": [[2.0, 4.0 + 0.1 * k]]})
    alpha, bravo = team
    assert sorted(alpha.bank.ids) == ["alpha.0", "bravo.0"]
    np.testing.assert_array_equal(alpha.received.fused["bravo"], [True])
    assert len(alpha.received.detections["bravo"]) == 1
    # one frame in which bravo does not couple its row: the detection still arrives, unfused
    alpha.begin_frame(3 * DT, IDENTITY, ZERO3, [det([2.0, 1.3])])
    bravo.begin_frame(3 * DT, IDENTITY, ZERO3, [det([2.0, 4.3])])
    to_alpha = bravo.exchange_for("alpha", IDENTITY, ZERO3, coupled=False)
    alpha.fuse([to_alpha])
    np.testing.assert_allclose(alpha.received.detections["bravo"], [[2.0, 4.3]])
    np.testing.assert_array_equal(alpha.received.fused["bravo"], [False])


# --------------------------------------------------------------------------------------------- provisional


def test_uncoupled_neighbour_tracks_are_shown_provisionally_but_never_adopted():
    """Alpha sees A; bravo sees A, and B and C 0.4 m apart, which alpha does not see. Alpha shows bravo's B
    and C (one sender's rows are distinct objects) in its own frame, not bravo's A (its own track explains
    it), and holds none of them; the frame it may no longer show them, they are gone."""
    cfg = config(confirm_hits=1)
    t_ba = gtsam.Pose2(1.0, 2.0, 0.3)  # bravo's frame into alpha's
    alignments = {("bravo", "alpha"): t_ba, ("alpha", "bravo"): t_ba.inverse()}
    alpha, bravo = KCFTracker("alpha", cfg), KCFTracker("bravo", cfg)
    a_in_bravo = np.array(t_ba.inverse().transformFrom(np.array([1.0, 1.0])))
    seen = {"alpha": [[1.0, 1.0]], "bravo": [a_in_bravo, [4.0, -2.0], [4.0, -1.6]]}
    for k in range(3):
        team_frame([alpha, bravo], k, seen, alignments, coupled=False, provisional={"alpha": {"bravo"}})
    assert alpha.bank.ids == ["alpha.0"] and bravo.bank.ids == ["bravo.0", "bravo.1", "bravo.2"]
    shown = {t.id: t.position for t in alpha.provisional_tracks()}
    assert sorted(shown) == ["bravo.1", "bravo.2"]
    np.testing.assert_allclose(shown["bravo.1"], t_ba.transformFrom(np.array([4.0, -2.0])), atol=0.05)
    assert reported_ids(alpha) == ["alpha.0", "bravo.1", "bravo.2"]
    assert reported_ids(bravo) == ["bravo.0", "bravo.1", "bravo.2"]  # alpha was not named for bravo
    team_frame([alpha, bravo], 3, seen, alignments, coupled=False, provisional={})
    assert reported_ids(alpha) == ["alpha.0"] and alpha.provisional_tracks() == ()


def test_a_provisional_track_keeps_its_id_when_a_second_sender_shows_the_object():
    """Charlie sees nothing. Bravo tracks an object first, and charlie shows it as bravo's; when alpha (first in
    sender order) shows the same object too, charlie keeps showing it under bravo's id (no identity switch)."""
    cfg = config(confirm_hits=1)
    team = [KCFTracker(name, cfg) for name in ("alpha", "bravo", "charlie")]
    provisional = {"charlie": {"alpha", "bravo"}}
    for k in range(2):
        team_frame(team, k, {"bravo": [[1.02, 0.99]]}, coupled=False, provisional=provisional)
    assert [t.id for t in team[2].provisional_tracks()] == ["bravo.0"]
    for k in range(2, 6):
        team_frame(team, k, {"alpha": [[1.0, 1.0]], "bravo": [[1.02, 0.99]]}, coupled=False, provisional=provisional)
        assert [t.id for t in team[2].provisional_tracks()] == ["bravo.0"], k


def test_one_object_shown_by_two_senders_is_shown_once_and_stale_rows_not_at_all():
    """Charlie sees nothing; alpha and bravo each track one object under their own ids: charlie shows
    alpha's row only. Rows their sender has not observed for three frames are not shown."""
    cfg = config(confirm_hits=1)
    team = [KCFTracker(name, cfg) for name in ("alpha", "bravo", "charlie")]
    seen = {"alpha": [[1.0, 1.0]], "bravo": [[1.02, 0.99]]}
    for k in range(2):
        team_frame(team, k, seen, coupled=False, provisional={"charlie": {"alpha", "bravo"}})
    charlie = team[2]
    assert [t.id for t in charlie.provisional_tracks()] == ["alpha.0"]
    assert len(charlie.bank) == 0
    for k in range(2, 5):
        team_frame(team, k, {}, coupled=False, provisional={"charlie": {"alpha", "bravo"}})
        assert bool(charlie.provisional_tracks()) is (k < 4)
