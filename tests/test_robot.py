"""The robot node: message validation (bad messages are rejected, logged, counted, and the robot goes on) and
a two-robot round trip over the in-process bus with fixed (``none``) aligners."""

from __future__ import annotations

import dataclasses
import logging

import gtsam
import numpy as np
import pytest

from motlee_graph.alignment.fixed import FixedAligner
from motlee_graph.config import Config, CorrespondenceConfig, TrackerConfig
from motlee_graph.io.messages import Detection, Detections, Odometry, Pose, Scenario
from motlee_graph.robot import Robot
from motlee_graph.transport import InProcessBus
from motlee_graph.transport.messages import Hello, MapShare, TrackExchange

R = np.eye(2) * 0.05**2
DT = 0.1
LOGGER = "motlee_graph.robot"


def tracker_config(**overrides) -> TrackerConfig:
    base = dict(
        own_pose_uncertainty="none",
        confirm_hits=2,
        confirmation="hits",  # these tests count hits (the track score has its own tests)
        coast_frames=10,
        kappa=50,
        gate_probability=0.999,
        report_max_coast_std=None,
    )
    base.update(overrides)
    return TrackerConfig(**base)


class RecordingAligner(FixedAligner):
    """A fixed aligner that keeps the last input that carried the neighbour's detections."""

    def update(self, frame):
        if frame.neighbor is not None:
            self.last_input = frame


def make_team(scenario: Scenario, config: Config | None = None, aligner=FixedAligner) -> dict[str, Robot]:
    config = config or Config(tracker=tracker_config())
    return {
        name: Robot(
            name,
            scenario,
            config,
            {n: aligner(name, n, scenario.initial_transform(name, n)) for n in scenario.neighbors(name)},
        )
        for name in scenario.robots
    }


def odometry(name: str, stamp: float, pose: gtsam.Pose2 | None = None) -> Odometry:
    return Odometry(name, stamp, Pose.from_gtsam(pose or gtsam.Pose2()), np.zeros((3, 3)))


def detections(name: str, stamp: float, points) -> Detections:
    return Detections(name, stamp, tuple(Detection("person", p, R) for p in points))


THREE = Scenario(name="three", robots=("alpha", "bravo", "charlie"), rate_hz=10.0, object_class="person")


def sense_all(team, k, seen):
    """Phase 1 for every robot; returns each robot's outgoing messages."""
    stamp = k * DT
    return {
        name: robot.sense(stamp, odometry(name, stamp), detections(name, stamp, seen.get(name, ())))
        for name, robot in team.items()
    }


def exchange(outgoing, sender, receiver) -> TrackExchange:
    (message,) = [m for m in outgoing[sender] if isinstance(m, TrackExchange) and m.receiver == receiver]
    return message


def deliver(team, outgoing, skip=()):
    """Deliver every message to its receivers (map shares to all neighbours)."""
    for sender, messages in outgoing.items():
        for message in messages:
            targets = [message.receiver] if isinstance(message, TrackExchange) else team[sender].neighbors
            for target in targets:
                if (sender, target) not in skip:
                    assert team[target].receive(message)


def test_bad_messages_are_rejected_logged_counted_and_the_robot_goes_on(caplog):
    team = make_team(THREE)
    twin = make_team(THREE)  # the same team, given only the good messages
    seen = {"alpha": [[2.0, 1.0]], "charlie": [[2.0, 1.0]]}
    bravo = team["bravo"]

    out = sense_all(team, 0, seen)
    twin_out = sense_all(twin, 0, seen)
    good = exchange(out, "alpha", "bravo")
    bad = [
        (exchange(out, "alpha", "charlie"), "wrong receiver"),  # addressed to another robot
        (dataclasses.replace(good, sender="zulu"), "unknown sender"),
        (Hello("zulu", 0.0), "unknown sender"),
        ("not a message", "unknown message type"),
        (object(), "unknown message type"),
        (dataclasses.replace(good, stamp=0.5), "wrong frame"),  # an exchange for another frame
    ]
    caplog.set_level(logging.ERROR, logger=LOGGER)
    for message, reason in bad:
        caplog.clear()
        assert bravo.receive(message) is False
        (record,) = [r for r in caplog.records if r.name == LOGGER]
        assert record.levelno == logging.ERROR
        assert "bravo rejected a message" in record.getMessage()
        assert reason in record.getMessage()
    deliver(team, out)  # the good ones, including alpha -> bravo
    caplog.clear()
    assert bravo.receive(good) is False  # a duplicate of an accepted exchange
    assert "duplicate" in caplog.text and "alpha" in caplog.text
    assert dict(bravo.rejected) == {
        "wrong receiver": 1,
        "unknown sender": 2,
        "unknown message type": 2,
        "wrong frame": 1,
        "duplicate": 1,
    }
    deliver(twin, twin_out)
    outputs = {name: robot.finish_frame() for name, robot in team.items()}
    twin_outputs = {name: robot.finish_frame() for name, robot in twin.items()}
    assert _same_tracks(outputs, twin_outputs)

    # a message for a closed frame is rejected too
    caplog.clear()
    assert bravo.receive(exchange(out, "charlie", "bravo")) is False
    assert "wrong frame" in caplog.text and "closed" in caplog.text

    # the robot goes on: the next frames work, and it ends up with exactly what its twin has
    for k in range(1, 4):
        out = sense_all(team, k, seen)
        twin_out = sense_all(twin, k, seen)
        if k == 1:
            stale = dataclasses.replace(exchange(out, "alpha", "bravo"), stamp=0.0)
            assert bravo.receive(stale) is False  # last frame's exchange, delivered late
        deliver(team, out)
        deliver(twin, twin_out)
        outputs = {name: robot.finish_frame() for name, robot in team.items()}
        twin_outputs = {name: robot.finish_frame() for name, robot in twin.items()}
        assert _same_tracks(outputs, twin_outputs)
    assert bravo.rejected["wrong frame"] == 3
    assert [t.id for t in outputs["bravo"].tracks.tracks] == ["alpha.0"]  # bravo follows the object
    for robot in twin.values():
        assert not robot.rejected


def _same_tracks(a, b) -> bool:
    for name in a:
        ta, tb = a[name].tracks.tracks, b[name].tracks.tracks
        if [t.id for t in ta] != [t.id for t in tb]:
            return False
        for x, y in zip(ta, tb, strict=True):
            np.testing.assert_array_equal(x.position, y.position)
            np.testing.assert_array_equal(x.covariance, y.covariance)
    return True


def test_stale_map_share_is_rejected(caplog):
    team = make_team(THREE)
    out = sense_all(team, 0, {})
    (share,) = [m for m in out["alpha"] if isinstance(m, MapShare)]
    newer = dataclasses.replace(share, stamp=0.05)
    bravo = team["bravo"]
    assert bravo.receive(newer)
    caplog.set_level(logging.ERROR, logger=LOGGER)
    assert bravo.receive(share) is False
    assert "stale map" in caplog.text
    assert bravo.rejected == {"stale map": 1}
    bravo.finish_frame()


def test_robot_needs_one_aligner_per_neighbour():
    config = Config(tracker=tracker_config())
    with pytest.raises(ValueError, match="aligners must cover exactly the neighbours"):
        Robot("alpha", THREE, config, {"bravo": FixedAligner("alpha", "bravo", None)})
    with pytest.raises(ValueError, match="not in the scenario"):
        Robot("zulu", THREE, config, {})


def test_missing_odometry_coasts_and_the_robot_goes_on(caplog):
    team = make_team(Scenario(name="solo", robots=("alpha",), rate_hz=10.0, object_class="person"))
    alpha = team["alpha"]
    for k in range(3):
        alpha.sense(k * DT, odometry("alpha", k * DT), detections("alpha", k * DT, [[1.0 + 0.1 * k, 0.0]]))
        out = alpha.finish_frame()
    (before,) = out.tracks.tracks
    caplog.set_level(logging.WARNING, logger=LOGGER)
    alpha.sense(3 * DT, None, detections("alpha", 3 * DT, [[50.0, 50.0]]))  # detections without a pose
    out = alpha.finish_frame()
    assert "no odometry" in caplog.text
    assert alpha.frames_without_odometry == 1
    (track,) = out.tracks.tracks  # the far detection was ignored, the track coasted
    np.testing.assert_allclose(track.position, before.position + DT * before.velocity, atol=1e-9)
    alpha.sense(4 * DT, odometry("alpha", 4 * DT), detections("alpha", 4 * DT, [[1.4, 0.0]]))
    assert [t.id for t in alpha.finish_frame().tracks.tracks] == ["alpha.0"]


# --------------------------------------------------------------------------------------------- round trip


def test_two_robot_round_trip_over_the_in_process_bus():
    """Alpha's and bravo's local frames differ by a known offset (initial_alignment, exact); both move with
    exact odometry. An object seen only by alpha is reported by bravo under alpha's id, at the right place in
    bravo's frame; an object both see is one track on each robot, fused from both."""
    b_alpha = gtsam.Pose2(0.0, 0.0, 0.0)
    b_bravo = gtsam.Pose2(4.0, -2.0, 0.6)  # bravo's local frame in the shared (world) frame
    scenario = Scenario(
        name="pair",
        robots=("alpha", "bravo"),
        rate_hz=10.0,
        object_class="person",
        landmark_class="cone",
        initial_alignment={"alpha": Pose.from_gtsam(b_alpha), "bravo": Pose.from_gtsam(b_bravo)},
    )
    # one fixed Q for both robots: each robot's own process-noise estimate would predict bravo's copy of
    # alpha's track with another Q, and the copies would then agree to about a millimetre, not exactly
    config = Config(tracker=tracker_config(process_noise_memory_frames=None))
    team = make_team(scenario, config, aligner=RecordingAligner)
    bus = InProcessBus(scenario)
    frames_of_local = {"alpha": b_alpha, "bravo": b_bravo}
    rng = np.random.default_rng(42)
    outputs = {}
    alignments = []
    for k in range(30):
        stamp = k * DT
        only_alpha = np.array([1.0 + 0.3 * stamp, 2.0 - 0.2 * stamp])  # world positions
        shared = np.array([3.0, 0.5 + 0.1 * stamp])
        for name, robot in team.items():
            pose = gtsam.Pose2(0.2 * stamp, 0.05 * stamp, 0.1 * stamp)  # T_local_body, exact
            world_t_body = frames_of_local[name].compose(pose)
            objects = [only_alpha, shared] if name == "alpha" else [shared]
            points = [world_t_body.transformTo(p) + rng.normal(size=2) * 0.01 for p in objects]
            for message in robot.sense(stamp, odometry(name, stamp, pose), detections(name, stamp, points)):
                bus.publish(message)
        for name, robot in team.items():
            for message in bus.drain(name):
                assert robot.receive(message), message
            outputs[name] = robot.finish_frame()
            alignments.extend(outputs[name].alignments)
    assert not team["alpha"].rejected and not team["bravo"].rejected
    # per frame alpha sent bravo one exchange, plus a map share every second (3 s: at 0, 1, 2 s)
    assert bus.messages_sent["alpha"] == 30 + 3
    tracks = {name: {t.id: t for t in out.tracks.tracks} for name, out in outputs.items()}
    assert len(tracks["alpha"]) == len(tracks["bravo"]) == 2
    t_ab = scenario.initial_transform("alpha", "bravo")
    # the object only alpha sees: bravo has it under alpha's id, in bravo's frame
    alpha_only_id = next(i for i, t in tracks["alpha"].items() if t.position[0] < 2.5)
    assert alpha_only_id.startswith("alpha.")
    assert alpha_only_id in tracks["bravo"]
    np.testing.assert_allclose(
        tracks["bravo"][alpha_only_id].position, t_ab.transformFrom(tracks["alpha"][alpha_only_id].position), atol=1e-6
    )
    truth_bravo = b_bravo.transformTo(np.array([1.0 + 0.3 * 2.9, 2.0 - 0.2 * 2.9]))
    np.testing.assert_allclose(tracks["bravo"][alpha_only_id].position, truth_bravo, atol=0.05)
    # the shared object: one track each, mapped onto each other
    (shared_alpha,) = [t for i, t in tracks["alpha"].items() if i != alpha_only_id]
    (shared_bravo,) = [t for i, t in tracks["bravo"].items() if i != alpha_only_id]
    np.testing.assert_allclose(shared_bravo.position, t_ab.transformFrom(shared_alpha.position), atol=0.02)
    assert team["alpha"].tracker.mappings.get(("bravo", shared_bravo.id)) == shared_alpha.id
    # bravo's aligner got alpha's two detections of the last frame, both fused into bravo's tracks
    last = team["bravo"].aligners["alpha"].last_input
    assert last.stamp == pytest.approx(2.9) and len(last.own.points) == 1 and len(last.neighbor.points) == 2
    np.testing.assert_array_equal(last.neighbor_fused, [True, True])
    # alignments: each robot reports its (fixed) estimate of every neighbour at least once a second
    for name, neighbor in (("alpha", "bravo"), ("bravo", "alpha")):
        stamps = [a.stamp for a in alignments if a.robot == name and a.neighbor == neighbor]
        assert stamps == pytest.approx([0.0, 1.0, 2.0])
        expected = Pose.from_gtsam(scenario.initial_transform(name, neighbor)).as_array()
        for a in alignments:
            if a.robot == name:
                np.testing.assert_allclose(a.transform.as_array(), expected, atol=1e-12)


def test_hello_resets_the_senders_id_mappings_and_triggers_a_map_share():
    cfg = Config(tracker=tracker_config(confirm_hits=1))
    team = make_team(THREE, cfg)
    seen = {name: [[2.0, 1.0]] for name in THREE.robots}
    for k in range(3):
        deliver(team, sense_all(team, k, seen))
        for robot in team.values():
            robot.finish_frame()
    bravo = team["bravo"]
    assert ("alpha", "alpha.0") in bravo.tracker.mappings
    out = sense_all(team, 3, seen)
    assert not any(isinstance(m, MapShare) for m in out["bravo"])  # not due: shared at 0 s, period 1 s
    assert bravo.receive(team["alpha"].hello(0.3))
    assert not any(key[0] == "alpha" for key in bravo.tracker.mappings)
    assert any(key[0] == "charlie" for key in bravo.tracker.mappings)
    deliver(team, out)
    for robot in team.values():
        robot.finish_frame()
    out = sense_all(team, 4, seen)
    assert any(isinstance(m, MapShare) for m in out["bravo"])  # re-shared for the (re)started robot
    deliver(team, out)
    for robot in team.values():
        assert len(robot.finish_frame().tracks.tracks) == 1
    assert bravo.tracker.mappings[("alpha", "alpha.0")] == "bravo.0"  # re-learned by association


def test_with_the_graph_aligner_a_neighbours_object_is_shown_before_the_first_check():
    """Graph aligners with an exact initial alignment: before the first relocalisation check nothing is
    coupled, yet bravo shows the object only alpha sees, provisionally under alpha's id and without holding a
    track of it; after the first check it holds its own copy under the same id."""
    from motlee_graph.alignment.graph import GraphAligner
    from motlee_graph.config import GraphConfig

    scenario = Scenario(
        name="pair",
        robots=("alpha", "bravo"),
        rate_hz=10.0,
        object_class="person",
        initial_alignment={"alpha": Pose(0.0, 0.0, 0.0), "bravo": Pose(4.0, -2.0, 0.6)},
    )
    b_bravo = gtsam.Pose2(4.0, -2.0, 0.6)

    def aligner(name, neighbor, initial):
        return GraphAligner(
            name, neighbor, initial, GraphConfig(correspondences=CorrespondenceConfig(use_static=False))
        )

    team = make_team(scenario, aligner=aligner)
    shown = {}
    for k in range(16):
        world = np.array([1.0 + 0.03 * k, 2.0])
        seen = {"alpha": [world], "bravo": []}
        outgoing = sense_all(team, k, seen)
        deliver(team, outgoing)
        shown[k] = {t.id: t.position for t in team["bravo"].finish_frame().tracks.tracks}
        team["alpha"].finish_frame()
        if k == 5:
            assert not exchange(outgoing, "alpha", "bravo").coupled.any()
            assert shown[k].keys() == {"alpha.0"} and len(team["bravo"].tracker.bank) == 0
            np.testing.assert_allclose(shown[k]["alpha.0"], b_bravo.transformTo(world), atol=0.05)
    assert all(shown[k].keys() == {"alpha.0"} for k in range(2, 16))
    assert team["bravo"].tracker.bank.ids == ["alpha.0"]


def test_graph_robots_share_their_own_alignment_estimates_and_see_the_teams_routes():
    """Map shares carry each robot's smoothed estimates (none for methods without a smoother); a receiver
    derives from them the reverse and the third-robot routes of its own pairs."""
    from motlee_graph.alignment.graph import GraphAligner

    poses = {"alpha": Pose(0.0, 0.0, 0.0), "bravo": Pose(4.0, -2.0, 0.6), "charlie": Pose(-3.0, 1.0, -0.4)}
    scenario = dataclasses.replace(THREE, initial_alignment=poses)
    team = make_team(scenario, aligner=GraphAligner)
    for k in range(31):  # the estimates are trusted (shared as such) once a relocalisation check has run
        outgoing = sense_all(team, k, {})
        shares = {s: [m for m in msgs if isinstance(m, MapShare)] for s, msgs in outgoing.items()}
        deliver(team, outgoing)
        for robot in team.values():
            robot.finish_frame()
    assert {e.neighbor for e in shares["alpha"][0].alignments} == {"bravo", "charlie"}
    assert all(e.trusted for e in shares["alpha"][0].alignments)
    stamp = 30 * DT
    own = {n: a.estimate(stamp) for n, a in team["alpha"].aligners.items()}
    routes = {r.via: r for r in team["alpha"].team.routes("bravo", stamp, own)}
    assert set(routes) == {"reverse", "charlie"}
    truth = scenario.initial_transform("alpha", "bravo")
    for route in routes.values():
        assert np.allclose(gtsam.Pose2.Logmap(route.transform.between(truth)), 0.0, atol=1e-9)
    fixed = make_team(THREE)
    assert all(m.alignments == () for msgs in sense_all(fixed, 0, {}).values() for m in msgs if isinstance(m, MapShare))
