"""The tracker's components on their own: the matching cascade, the frame state, id mapping, initiation,
management (loss, merging) and the exchange builder, through their public APIs."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

from motlee_graph.config import TrackerConfig
from motlee_graph.io.messages import Detection
from motlee_graph.tracking import KCFTracker
from motlee_graph.tracking.association import assign_cascade
from motlee_graph.tracking.bank import TrackBank
from motlee_graph.tracking.exchange import NeighborSightings, build_exchange
from motlee_graph.tracking.frame import FrameState
from motlee_graph.tracking.initiation import TrackInitiator, initial_covariance
from motlee_graph.tracking.management import DuplicateMerger, lose, lost_rows
from motlee_graph.tracking.mapping import TrackMapper
from motlee_graph.tracking.measurements import LocalDetections, OwnDetections

IDENTITY = gtsam.Pose2()
ZERO3 = np.zeros((3, 3))
R = np.eye(2) * 0.05**2
CFG = TrackerConfig(
    own_pose_uncertainty="none",
    confirm_hits=2,
    confirmation="hits",  # these tests count hits (the track score has its own tests)
    coast_frames=5,
    merge_frames=2,
    merge_distance=0.3,
)


def bank_with(points, *, established=False) -> TrackBank:
    bank = TrackBank()
    n = len(points)
    states = np.zeros((n, 4))
    states[:, :2] = points
    bank.append(
        [f"t.{i}" for i in range(n)],
        states,
        np.stack([initial_covariance(R, 1.0)] * n),
        hits=np.ones(n, dtype=np.int64),
        staleness=np.zeros(n, dtype=np.int64),
        confirmed=np.full(n, established),
        established=np.full(n, established),
        created=0.0,
    )
    return bank


def test_cascade_gives_earlier_stages_first_pick_and_returns_the_rest():
    points = np.array([[0.0, 0.0], [10.0, 0.0]])
    covariances = np.stack([R, R])
    positions = np.array([[0.05, 0.0], [0.0, 0.05]])
    position_covariances = np.stack([R, R])
    stages = [(np.array([1]), False), (np.array([0]), True)]
    pairs, unassigned = assign_cascade(points, covariances, positions, position_covariances, stages, gate=9.0)
    assert pairs == [(0, 1, 0)]  # track 1 (stage 0) takes the measurement track 0 would have explained as well
    assert unassigned == [1]


def test_frame_state_grows_and_filters_every_row_field():
    detections = LocalDetections(np.array([[1.0, 2.0]]), R[None], R[None] / 2)
    frame = FrameState(1.0, 2, detections, np.zeros(2, dtype=np.int64))
    frame.record_own(1, 0)
    frame.grow(3)
    assert frame.own_observed.tolist() == [False, True, False] and np.isnan(frame.own_points[2]).all()
    frame.keep(np.array([False, True, True]))
    np.testing.assert_array_equal(frame.own_points[0], [1.0, 2.0])
    np.testing.assert_array_equal(frame.own_noise[0], R / 2)
    assert frame.own_measured(4).tolist() == [True, False, True, True]


def test_own_detections_keep_the_tracked_class_in_the_local_frame():
    sensing = OwnDetections("person", "none", 2.0)
    pose = gtsam.Pose2(1.0, 0.0, np.pi / 2)
    own = sensing(0.0, pose, ZERO3, [Detection("person", np.array([1.0, 0.0]), R), Detection("cone", np.ones(2), R)])
    assert len(own) == 1
    np.testing.assert_allclose(own.points, [[1.0, 1.0]], atol=1e-12)
    assert len(sensing(0.1, pose, ZERO3, [])) == 0


def test_initiator_numbers_ids_and_backs_a_reacquired_track_up_once():
    bank = TrackBank()
    initiator = TrackInitiator("alpha", CFG)
    initiator.start(bank, np.array([[0.0, 0.0], [5.0, 0.0]]), np.stack([R, R]), stamp=0.0)
    initiator.start(bank, np.array([[9.0, 0.0]]), R[None], stamp=0.1)
    assert bank.ids == ["alpha.0", "alpha.1", "alpha.2"] and not bank.confirmed.any()
    before = bank.states[0].copy()
    initiator.reacquire(bank, 0, np.array([1.0, 1.0]), R)
    initiator.reacquire(bank, 0, np.array([2.0, 2.0]), R)
    np.testing.assert_array_equal(bank.backup_states[0], before)
    np.testing.assert_array_equal(bank.states[0], [2.0, 2.0, 0.0, 0.0])
    assert bank.hits[0] == 0 and bank.has_backup[0]


def test_lose_forgets_the_velocity():
    bank = bank_with([[0.0, 0.0]], established=True)
    bank.states[0, 2:] = [1.0, -1.0]
    bank.covariances[0, 0, 2] = bank.covariances[0, 2, 0] = 0.01
    lose(bank, np.array([True]), speed_sigma=2.0)
    np.testing.assert_array_equal(bank.states[0, 2:], [0.0, 0.0])
    np.testing.assert_array_equal(bank.covariances[0, 2:, 2:], np.eye(2) * 4.0)
    assert bank.covariances[0, 0, 2] == 0.0 and not bank.confirmed[0]


def test_merger_needs_merge_frames_in_a_row_and_keeps_the_established_track():
    bank = bank_with([[0.0, 0.0], [0.05, 0.0]])
    bank.established[1] = bank.confirmed[1] = True
    merger = DuplicateMerger(CFG)
    measured = np.zeros(2, dtype=bool)
    assert merger.merge(bank, measured) == [] and merger.streaks == {("t.0", "t.1"): 1}
    assert merger.merge(bank, measured) == [("t.0", "t.1")]
    assert bank.ids == ["t.1"] and merger.streaks == {}
    assert not lost_rows(bank, CFG.coast_frames).any()


def test_merger_never_merges_two_tracks_measured_in_the_same_frame():
    bank = bank_with([[0.0, 0.0], [0.05, 0.0]])
    merger = DuplicateMerger(CFG)
    for _ in range(3):
        assert merger.merge(bank, np.ones(2, dtype=bool)) == []
    assert len(bank) == 2


def exchange_from(points, *, frames=3):
    """bravo's exchange to alpha after ``frames`` frames of detecting ``points`` (identity alignment)."""
    bravo = KCFTracker("bravo", CFG)
    for k in range(frames):
        bravo.begin_frame(0.1 * k, IDENTITY, ZERO3, [Detection("person", np.asarray(p, float), R) for p in points])
        if k < frames - 1:
            bravo.fuse([])
    return bravo.exchange_for("alpha", IDENTITY, None)


def test_mapper_adopts_an_unknown_confirmed_row_and_associates_a_close_one():
    exchange = exchange_from([[0.0, 0.0], [5.0, 0.0]])
    bank = bank_with([[5.02, 0.0]])
    mapper = TrackMapper(CFG)
    pairs = mapper.map(exchange, bank, np.zeros(1, dtype=bool), np.zeros(1, dtype=bool))
    assert pairs == [(1, 0), (0, None)]
    # the never-confirmed local track takes the smaller id, and the link follows it
    assert bank.ids == ["bravo.1"] and mapper.links == {("bravo", "bravo.1"): "bravo.1"}


def test_mapper_pairs_an_unknown_row_with_an_established_track_before_a_nearer_tentative_one():
    # bravo's person at (5, 0); alpha holds an established track of it at (4.8, 0) and, nearer the row, a
    # tentative track started at a false alarm at (5.05, 0): the row must go to the established track (a
    # tentative track taking it would be confirmed by bravo's support next to the established one: a duplicate)
    exchange = exchange_from([[5.0, 0.0]])
    bank = bank_with([[4.8, 0.0], [5.05, 0.0]])
    bank.established[0] = bank.confirmed[0] = True
    mapper = TrackMapper(CFG)
    pairs = mapper.map(exchange, bank, np.zeros(2, dtype=bool), np.zeros(2, dtype=bool))
    assert pairs == [(0, 0)]
    assert bank.ids == ["t.0", "t.1"] and mapper.links == {("bravo", "bravo.0"): "t.0"}
    # with no established track in the gate, the tentative one takes the row (and converges to its id)
    exchange = exchange_from([[5.0, 0.0]])
    bank = bank_with([[9.0, 0.0], [5.05, 0.0]])
    bank.established[0] = bank.confirmed[0] = True
    pairs = TrackMapper(CFG).map(exchange, bank, np.zeros(2, dtype=bool), np.zeros(2, dtype=bool))
    assert pairs == [(0, 1)] and bank.ids == ["t.0", "bravo.0"]


def test_mapper_drops_a_link_that_became_inconsistent():
    exchange = exchange_from([[0.0, 0.0]])
    bank = bank_with([[8.0, 0.0]], established=True)
    mapper = TrackMapper(CFG)
    mapper.link("bravo", "bravo.0", "t.0")
    pairs = mapper.map(exchange, bank, np.zeros(1, dtype=bool), np.zeros(1, dtype=bool))
    assert pairs == [(0, None)] and ("bravo", "bravo.0") not in mapper.links
    mapper.link("bravo", "bravo.0", "t.0")
    mapper.rename("t.0", "t.9")
    assert mapper.links == {("bravo", "bravo.0"): "t.9"}
    mapper.keep_only({"t.1"})
    assert mapper.links == {}


def test_build_exchange_couples_only_rows_where_the_alignment_is_certain_enough():
    tracker = KCFTracker("alpha", dataclasses.replace(CFG, coupling_sigma=0.5))
    tracker.begin_frame(0.0, IDENTITY, ZERO3, [Detection("person", np.array(p), R) for p in ([0.5, 0.0], [20.0, 0])])
    tracker.fuse([])
    tracker.begin_frame(0.1, IDENTITY, ZERO3, [])
    sigma = np.diag([0.01, 0.01, 0.01]) ** 2 * 100  # 0.1 m, 0.1 rad
    exchange = tracker.exchange_for("bravo", IDENTITY, sigma, smoothed=True)
    assert exchange.coupled.tolist() == [True, False]  # 20 m out, 0.1 rad of heading error is 2 m
    # a realignment's heuristic covariance gates nothing
    assert tracker.exchange_for("bravo", IDENTITY, sigma).coupled is None  # None: every row
    with pytest.raises(ValueError, match="alignment_error"):
        build_exchange(
            "alpha",
            "bravo",
            tracker.bank,
            None,
            IDENTITY,
            sigma,
            None,
            coupled=True,
            coupling_sigma=None,
            alignment_error="pink",
        )


def test_a_coupled_row_stays_coupled_within_the_release_band_and_a_new_one_needs_the_bound():
    """``coupling_release``: a track whose projected alignment error grows just past ``coupling_sigma`` stays
    coupled (it was coupled in the last message), and drops out beyond ``release`` times it; one never coupled
    needs ``coupling_sigma`` itself. Without the hysteresis (release 1) it flips at the bound."""
    near, far = [Detection("person", np.array(p), R) for p in ([5.0, 0.0], [9.0, 0.0])]

    def coupled_rows(release, headings):
        tracker = KCFTracker("alpha", dataclasses.replace(CFG, coupling_sigma=0.5, coupling_release=release))
        tracker.begin_frame(0.0, IDENTITY, ZERO3, [near, far])
        tracker.fuse([])
        out = []
        for k, heading in enumerate(headings):  # the heading sigma [rad] of Sigma_i^j, frame by frame
            tracker.begin_frame(0.1 * (k + 1), IDENTITY, ZERO3, [near, far])
            sigma = np.diag([1e-6, 1e-6, heading**2])
            out.append(tracker.exchange_for("bravo", IDENTITY, sigma, smoothed=True).coupled)
            tracker.fuse([])
        return [None if rows is None else rows.tolist() for rows in out]

    # 0.5 m at 5 m is 0.1 rad: the near track is at the bound at 0.1, the far one at 0.056
    headings = [0.09, 0.11, 0.09, 0.11, 0.16, 0.11, 0.09]
    near_only, neither = [True, False], [False, False]
    flipping = [near_only, neither, near_only, neither, neither, neither, near_only]
    assert coupled_rows(1.0, headings) == flipping
    held = [near_only, near_only, near_only, near_only, neither, neither, near_only]
    assert coupled_rows(1.5, headings) == held  # once out, back only under the bound itself


def test_received_is_one_frozen_record_of_what_the_exchanges_carried():
    alpha = KCFTracker("alpha", CFG)
    assert isinstance(alpha.received, NeighborSightings) and alpha.received.detections == {}
    exchange = exchange_from([[0.0, 0.0]], frames=1)
    alpha.begin_frame(0.0, IDENTITY, ZERO3, [])
    alpha.fuse([exchange])
    assert set(alpha.received.detections) == set(alpha.received.fused) == {exchange.sender}
    with pytest.raises(dataclasses.FrozenInstanceError):
        alpha.received.detections = {}
    alpha.mappings = {}
    assert alpha.mapper.links == {}
