"""End-to-end scoring of tiny synthetic LOG/OUT pairs written with LogWriter, and the evaluate CLI."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
import pytest

from motlee_graph.cli import main
from motlee_graph.evaluation import LogMismatchError, evaluate, format_table
from motlee_graph.evaluation.groundtruth import world_from_local
from motlee_graph.io import (
    FrameAlignment,
    GroundTruthObject,
    GroundTruthObjects,
    GroundTruthPoses,
    LogFormatError,
    LogWriter,
    Odometry,
    Pose,
    Scenario,
    Track,
    Tracks,
)

# ------------------------------------------------------------------------------------------- builders

T0 = 1.7e9  # Unix-like stamps, which are not exact to the nanosecond


def default_gt(robot: str, k: int) -> tuple[float, float, float]:
    r = ord(robot[0]) - ord("a")
    return (4.0 * r + 0.1 * k, 3.0 * r - 0.05 * k, 0.3 * r + 0.02 * k)


def default_odometry(robot: str, k: int) -> tuple[float, float, float]:
    """Odometry in a local frame offset from the world, with drift that grows with k."""
    x, y, theta = default_gt(robot, k)
    return (0.5 * x - 0.2 * y + 1.0 + 0.01 * k, 0.3 * x + 0.5 * y - 2.0 - 0.005 * k, theta - 0.4 + 0.003 * k)


@dataclass
class Scene:
    """A synthetic team. Callables take (robot, k) or k; tracks are given in the world and written in the
    robot's local frame, through the true ``W_T_Li``; None for a robot's tracks means no message."""

    frames: int = 20
    robots: tuple[str, ...] = ("a", "b")
    rate_hz: float = 10.0
    object_class: str = "person"
    name: str = "synthetic"
    gt: Callable = default_gt
    odometry: Callable = default_odometry
    objects: Callable = lambda k: []
    tracks: Callable = lambda robot, k: []
    alignments: Callable = lambda robot, k: []
    links: tuple | None = None
    out_name: str | None = None
    out_stamp_offset: float = 0.0
    out_odometry: Callable | None = None
    extra: dict = field(default_factory=dict)

    def stamp(self, k: int) -> float:
        return T0 + k / self.rate_hz

    def world_from_local(self, robot: str, k: int) -> gtsam.Pose2:
        return world_from_local(Pose(*self.gt(robot, k)), Pose(*self.odometry(robot, k)))

    def to_local(self, robot: str, k: int, world_point) -> np.ndarray:
        return np.array(self.world_from_local(robot, k).transformTo(np.asarray(world_point, dtype=float)))


def scenario_of(scene: Scene, name: str | None = None) -> Scenario:
    return Scenario(
        name=name or scene.name,
        robots=scene.robots,
        rate_hz=scene.rate_hz,
        object_class=scene.object_class,
        links=scene.links,
    )


def write_logs(tmp_path, scene: Scene):
    log_path, out_path = tmp_path / "log.mcap", tmp_path / "out.mcap"
    cov3 = np.diag([1e-4, 1e-4, 1e-6])
    with LogWriter(log_path) as writer:
        writer.write(scenario_of(scene))
        for k in range(scene.frames):
            stamp = scene.stamp(k)
            for robot in scene.robots:
                writer.write(Odometry(robot, stamp, Pose(*scene.odometry(robot, k)), cov3))
            writer.write(GroundTruthPoses(stamp, {robot: Pose(*scene.gt(robot, k)) for robot in scene.robots}))
            objects = [GroundTruthObject(i, c, p, tuple(o)) for i, c, p, o in scene.objects(k)]
            writer.write(GroundTruthObjects(stamp, tuple(objects)))
    with LogWriter(out_path) as writer:
        writer.write(scenario_of(scene, scene.out_name))
        for k in range(scene.frames):
            stamp = scene.stamp(k) + scene.out_stamp_offset
            for robot in scene.robots:
                pose = scene.out_odometry(robot, k) if scene.out_odometry else scene.odometry(robot, k)
                writer.write(Odometry(robot, stamp, Pose(*pose), cov3))
            for robot in scene.robots:
                tracks = scene.tracks(robot, k)
                if tracks is None:
                    continue
                message = [
                    Track(track_id, scene.to_local(robot, k, p), [0.0, 0.0], np.eye(4) * 0.1) for track_id, p in tracks
                ]
                writer.write(Tracks(robot, stamp, tuple(message)))
            for robot in scene.robots:
                for neighbor, transform, covariance in scene.alignments(robot, k):
                    writer.write(FrameAlignment(robot, neighbor, stamp, Pose(*transform), covariance))
    return log_path, out_path


def walker(k: int, offset: float = 0.0) -> tuple[float, float]:
    return (1.0 + 0.2 * k + offset, 2.0 - 0.1 * k)


def people(k: int, observed=("a",)):
    return [("p1", "person", walker(k), observed), ("p2", "person", walker(k, 10.0), observed)]


def perfect_tracks(robot: str, k: int):
    return [(f"{robot}-1", walker(k)), (f"{robot}-2", walker(k, 10.0))]


# ------------------------------------------------------------------------------------------- tracking


def test_perfect_tracks_score_perfectly_despite_drift(tmp_path):
    scene = Scene(frames=30, objects=people, tracks=perfect_tracks)
    result = evaluate(*write_logs(tmp_path, scene))
    for robot in scene.robots:
        mot = result.robot(robot).mot
        assert mot.mota == pytest.approx(1.0)
        assert mot.idf1 == pytest.approx(1.0)
        assert mot.motp == pytest.approx(0.0, abs=1e-6)
        assert (mot.false_positives, mot.misses, mot.switches) == (0, 0, 0)
        assert mot.objects == 60 and mot.matches == 60 and mot.frames == 30
        assert result.robot(robot).frames_missing == 0
    assert result.team.mota == pytest.approx(1.0)
    assert result.frames == 30
    # Drift is real: a track written in the odometry frame as if it were the world is far off.
    assert np.linalg.norm(scene.to_local("a", 29, walker(29)) - np.array(walker(29))) > 1.0


def test_tracks_in_the_wrong_frame_are_not_matched(tmp_path):
    """Control for the drift test: the same tracks without the local-frame transform all miss."""
    scene = Scene(frames=10, objects=people)
    scene.tracks = lambda robot, k: [
        (f"{robot}-1", tuple(2 * np.array(walker(k)) - scene.to_local(robot, k, walker(k))))
    ]
    result = evaluate(*write_logs(tmp_path, scene))
    assert result.robot("a").mot.matches == 0
    assert result.robot("a").mot.misses == 20


def test_known_false_positives_misses_and_switches(tmp_path):
    def tracks(robot, k):
        if robot == "b":
            return perfect_tracks(robot, k)
        out = [("t1" if k < 10 else "t2", walker(k))]  # one identity switch at k = 10
        if k not in (5, 6):  # two misses of p2
            out.append(("t3", (walker(k, 10.0)[0] + 0.3, walker(k, 10.0)[1] + 0.4)))  # 0.5 m off
        if k in (3, 12, 13):  # three false positives
            out.append((f"ghost{k}", (50.0, 50.0)))
        return out

    result = evaluate(*write_logs(tmp_path, Scene(frames=20, objects=people, tracks=tracks)))
    mot = result.robot("a").mot
    assert (mot.false_positives, mot.misses, mot.switches, mot.objects) == (3, 2, 1, 40)
    assert mot.mota == pytest.approx(1.0 - (3 + 2 + 1) / 40)
    assert mot.motp == pytest.approx((20 * 0.0 + 18 * 0.5) / 38, abs=1e-6)
    assert result.robot("b").mot.mota == pytest.approx(1.0)
    assert result.team.mota == pytest.approx((1.0 - 6 / 40 + 1.0) / 2)
    assert (result.team.false_positives, result.team.misses, result.team.switches) == (3, 2, 1)
    assert result.team.idf1 == pytest.approx((result.robot("a").mot.idf1 + 1.0) / 2)


def test_team_id_agreement_counts_pairs_of_robots_naming_an_object_alike(tmp_path):
    """Three robots track two people for 20 frames. p1: a and b share the id "x" throughout, c calls it "y" in
    the first 10 frames and "x" after; p2: all three agree, except that b does not see it in frames 0-4.
    Pairs per frame: p1 3 (agreeing: 1 while c differs, 3 after), p2 3 (1 pair, a-c, in frames 0-4)."""

    def tracks(robot, k):
        out = [("y" if robot == "c" and k < 10 else "x", walker(k))]
        if not (robot == "b" and k < 5):
            out.append(("z", walker(k, 10.0)))
        return out

    scene = Scene(frames=20, robots=("a", "b", "c"), objects=people, tracks=tracks)
    result = evaluate(*write_logs(tmp_path, scene))
    pairs = 20 * 3 + 15 * 3 + 5 * 1
    agreeing = 10 * 1 + 10 * 3 + 15 * 3 + 5 * 1
    assert result.team.id_agreement_pairs == pairs
    assert result.team.id_agreement == pytest.approx(agreeing / pairs)
    assert result.to_dict(include_series=False)["tracking"]["team"]["id_agreement"] == pytest.approx(agreeing / pairs)


def test_team_id_agreement_is_undefined_for_one_robot(tmp_path):
    result = evaluate(*write_logs(tmp_path, Scene(frames=5, robots=("a",), objects=people, tracks=perfect_tracks)))
    assert result.team.id_agreement_pairs == 0 and math.isnan(result.team.id_agreement)


def test_tracks_near_uncounted_objects_are_ignored(tmp_path):
    def objects(k):
        return [
            ("p1", "person", walker(k), ("a",)),
            ("hidden", "person", (20.0, 0.0), ()),  # observed by nobody: does not count
            ("cone1", "cone", (30.0, 0.0), ("a", "b")),  # another class: does not count
        ]

    def tracks(robot, k):
        return [
            ("t1", walker(k)),  # near a counted object: a TP
            ("t2", (20.5, 0.0)),  # near the unobserved person: ignored
            ("t3", (30.0, 0.7)),  # near the cone: ignored
            ("t4", (21.5, 0.0)),  # 1.5 m from the unobserved person: an FP
        ]

    result = evaluate(*write_logs(tmp_path, Scene(frames=10, objects=objects, tracks=tracks)))
    for robot in ("a", "b"):
        entry = result.robot(robot)
        assert entry.mot.matches == 10
        assert entry.mot.false_positives == 10
        assert entry.mot.misses == 0
        assert entry.mot.objects == 10
        assert entry.tracks_ignored == 20


def test_an_object_becomes_counted_when_observed(tmp_path):
    # p1 is seen only in frames 5..9; before that a track on it is ignored, not an FP and not a TP.
    def objects(k):
        return [("p1", "person", walker(k), ("b",) if k >= 5 else ())]

    result = evaluate(*write_logs(tmp_path, Scene(frames=10, objects=objects, tracks=lambda r, k: [("t", walker(k))])))
    mot = result.robot("a").mot
    assert (mot.objects, mot.matches, mot.false_positives) == (5, 5, 0)
    assert result.robot("a").tracks_ignored == 5


def test_robots_are_not_objects_for_themselves(tmp_path):
    scene = Scene(frames=10, object_class="robot")

    def objects(k):
        return [
            ("a", "robot", scene.gt("a", k)[:2], ("b",)),
            ("b", "robot", scene.gt("b", k)[:2], ("a",)),
        ]

    def tracks(robot, k):
        other = "b" if robot == "a" else "a"
        # Each robot tracks the other robot and (wrongly) itself.
        return [("other", scene.gt(other, k)[:2]), ("self", scene.gt(robot, k)[:2])]

    scene.objects, scene.tracks = objects, tracks
    result = evaluate(*write_logs(tmp_path, scene))
    for robot in scene.robots:
        entry = result.robot(robot)
        assert entry.mot.objects == 10  # only the other robot counts
        assert entry.mot.matches == 10
        assert entry.mot.false_positives == 0
        assert entry.tracks_ignored == 10
        assert entry.mot.mota == pytest.approx(1.0)


def test_robot_is_scored_on_objects_only_its_neighbours_see(tmp_path):
    def objects(k):
        return [("p1", "person", walker(k), ("a",)), ("p2", "person", walker(k, 10.0), ("b",))]

    def tracks(robot, k):
        return [("t1", walker(k))] if robot == "a" else perfect_tracks(robot, k)

    result = evaluate(*write_logs(tmp_path, Scene(frames=10, objects=objects, tracks=tracks)))
    a = result.robot("a").mot
    assert (a.objects, a.matches, a.misses) == (20, 10, 10)  # p2, seen only by b, counts for a
    assert a.mota == pytest.approx(0.5)
    assert result.robot("b").mot.mota == pytest.approx(1.0)


def test_frames_missing_in_output_count_as_no_tracks(tmp_path):
    def tracks(robot, k):
        return None if robot == "a" and k in (2, 3, 4) else perfect_tracks(robot, k)

    result = evaluate(*write_logs(tmp_path, Scene(frames=10, objects=people, tracks=tracks)))
    a = result.robot("a")
    assert a.frames_missing == 3
    assert a.mot.misses == 6
    assert result.robot("b").frames_missing == 0
    assert result.team.frames_missing == 3
    assert "missing" in format_table(result)


def test_sliding_window_mota_on_a_designed_sequence(tmp_path):
    # 15 s at 10 Hz, one person; robot a misses it in frames 100..109. Windows of 100 frames start at
    # frames 0..50; the window starting at s holds min(s, 10) misses.
    def tracks(robot, k):
        return [] if robot == "a" and 100 <= k < 110 else [("t", walker(k))]

    objects = lambda k: [("p1", "person", walker(k), ("a",))]  # noqa: E731
    result = evaluate(*write_logs(tmp_path, Scene(frames=150, objects=objects, tracks=tracks)))
    window = result.robot("a").window
    expected = [1.0 - min(s, 10) / 100.0 for s in range(51)]
    assert window.windows == 51
    np.testing.assert_allclose(window.mota, expected)
    assert window.mean == pytest.approx(np.mean(expected))
    assert window.mean == pytest.approx(1.0 - 455.0 / 5100.0)
    assert window.min == pytest.approx(0.9)
    assert window.end_stamps[0] == pytest.approx(T0 + 9.9)
    assert window.end_stamps[-1] == pytest.approx(T0 + 14.9)
    assert result.robot("a").mot.mota == pytest.approx(1.0 - 10 / 150)
    b = result.robot("b").window
    assert b.mean == pytest.approx(1.0) and b.min == pytest.approx(1.0)
    assert result.team.window_mean == pytest.approx((window.mean + 1.0) / 2)
    assert result.team.window_min == pytest.approx((0.9 + 1.0) / 2)
    np.testing.assert_allclose(result.team.window_mota, (np.array(expected) + 1.0) / 2)


def test_no_objects_gives_undefined_mota_and_null_json(tmp_path):
    result = evaluate(*write_logs(tmp_path, Scene(frames=5)))
    assert math.isnan(result.robot("a").mot.mota)
    assert result.robot("a").window.windows == 0
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert data["tracking"]["robots"]["a"]["mota"] is None
    assert data["alignment"]["pooled"]["messages"] == 0
    table = format_table(result)
    assert "team" in table and "no alignment messages for: a->b, b->a" in table


# ------------------------------------------------------------------------------------------- alignment


def true_transform(scene: Scene, robot: str, neighbor: str, k: int) -> gtsam.Pose2:
    return scene.world_from_local(neighbor, k).between(scene.world_from_local(robot, k))


SIGMA = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.01]])


def perturbed(truth: gtsam.Pose2, xi) -> tuple[float, float, float]:
    """The estimate with ``Log(inv(T_est) * T_true) = xi``."""
    estimate = truth.compose(gtsam.Pose2.Expmap(np.asarray(xi, dtype=float)).inverse())
    return (estimate.x(), estimate.y(), estimate.theta())


def test_alignment_error_and_nees_of_known_perturbations(tmp_path):
    scene = Scene(frames=10)
    xi_ab = np.array([0.3, -0.4, 0.1])
    xi_ba = np.array([0.0, 0.2, -0.05])

    def alignments(robot, k):
        if k % 2:  # every other frame
            return []
        if robot == "a":
            return [("b", perturbed(true_transform(scene, "a", "b", k), xi_ab), SIGMA)]
        covariance = np.zeros((3, 3)) if k == 0 else SIGMA  # singular at k = 0
        return [("a", perturbed(true_transform(scene, "b", "a", k), xi_ba), covariance)]

    scene.alignments = alignments
    result = evaluate(*write_logs(tmp_path, scene))
    ab, ba = result.pair("a", "b"), result.pair("b", "a")
    assert ab.messages == 5 and ba.messages == 5
    assert ab.translation_median == pytest.approx(0.5, abs=1e-6)
    assert ab.translation_p95 == pytest.approx(0.5, abs=1e-6)
    assert ab.heading_median_deg == pytest.approx(np.degrees(0.1), abs=1e-5)
    nees_ab = xi_ab @ np.linalg.solve(SIGMA, xi_ab)
    nees_ba = xi_ba @ np.linalg.solve(SIGMA, xi_ba)
    assert ab.nees_mean == pytest.approx(nees_ab, rel=1e-5)
    assert ab.nees_fraction_under_bound == (1.0 if nees_ab < 7.815 else 0.0)
    assert ab.singular_covariances == 0
    assert ba.singular_covariances == 1 and ba.nees_messages == 4
    assert ba.nees_mean == pytest.approx(nees_ba, rel=1e-5)
    assert ba.translation_median == pytest.approx(0.2, abs=1e-6)
    pooled = result.alignment
    assert pooled.messages == 10 and pooled.singular_covariances == 1 and pooled.nees_messages == 9
    assert pooled.nees_mean == pytest.approx((5 * nees_ab + 4 * nees_ba) / 9, rel=1e-5)
    assert pooled.translation_median == pytest.approx(0.35, abs=1e-6)
    assert len(result.alignment_series) == 10
    first = result.alignment_series[0]
    assert (first.robot, first.neighbor) == ("a", "b")
    np.testing.assert_allclose(first.xi, xi_ab, atol=1e-6)
    singular = [s for s in result.alignment_series if s.singular]
    assert len(singular) == 1 and math.isnan(singular[0].nees)
    assert result.pairs_without_alignment == ()


def test_pairs_without_alignment_are_reported(tmp_path):
    scene = Scene(frames=3, robots=("a", "b", "c"), links=(("a", "b"), ("b", "c")))
    scene.alignments = lambda robot, k: (
        [("b", perturbed(true_transform(scene, "a", "b", k), [0, 0, 0]), SIGMA)] if robot == "a" else []
    )
    result = evaluate(*write_logs(tmp_path, scene))
    assert result.pair("a", "b").translation_median == pytest.approx(0.0, abs=1e-6)
    assert result.pairs_without_alignment == (("b", "a"), ("b", "c"), ("c", "b"))


# ------------------------------------------------------------------------------------------- mismatches


def test_output_of_another_scenario_is_rejected(tmp_path):
    with pytest.raises(LogMismatchError, match=r"/scenario differs \(name"):
        evaluate(*write_logs(tmp_path, Scene(frames=3, out_name="other")))


def test_output_with_other_stamps_is_rejected(tmp_path):
    with pytest.raises(LogMismatchError, match="LOG has none within 1 ms"):
        evaluate(*write_logs(tmp_path, Scene(frames=3, out_stamp_offset=0.05)))


def test_output_stamps_within_tolerance_are_accepted(tmp_path):
    scene = Scene(frames=3, objects=people, tracks=perfect_tracks, out_stamp_offset=0.0004)
    assert evaluate(*write_logs(tmp_path, scene)).team.mota == pytest.approx(1.0)


def test_output_with_other_odometry_is_rejected(tmp_path):
    def odometry(robot, k):
        x, y, theta = default_odometry(robot, k)
        return (x + (0.1 if robot == "b" and k == 2 else 0.0), y, theta)

    with pytest.raises(LogMismatchError, match=r"/b/odometry at stamp .* in OUT"):
        evaluate(*write_logs(tmp_path, Scene(frames=3, out_odometry=odometry)))


def test_log_without_ground_truth_is_rejected(tmp_path):
    _, out_path = write_logs(tmp_path, Scene(frames=3))
    with pytest.raises(LogFormatError, match="/groundtruth/poses"):
        evaluate(out_path, out_path)


def test_duplicate_track_ids_are_rejected(tmp_path):
    scene = Scene(frames=2, tracks=lambda r, k: [("t", (0.0, 0.0)), ("t", (5.0, 0.0))])
    with pytest.raises(LogFormatError, match="track id 't' twice"):
        evaluate(*write_logs(tmp_path, scene))


def test_logs_can_be_passed_in_memory(tmp_path):
    from motlee_graph.io import read_log

    log_path, out_path = write_logs(tmp_path, Scene(frames=5, objects=people, tracks=perfect_tracks))
    result = evaluate(read_log(log_path), read_log(out_path))
    assert result.team.mota == pytest.approx(1.0)
    log = read_log(log_path)
    with pytest.raises(LogMismatchError, match="differs"):
        evaluate(log, replace(read_log(out_path), scenario=replace(log.scenario, object_class="robot")))


# ------------------------------------------------------------------------------------------- CLI


@pytest.fixture
def builtin_cli(monkeypatch):
    """The CLI without front-end commands, so these tests do not depend on ``frontends``."""
    monkeypatch.setattr("motlee_graph.cli.entry_points", lambda group: [])


def test_cli_prints_a_table_and_json(tmp_path, capsys, builtin_cli):
    scene = Scene(frames=12, objects=people, tracks=perfect_tracks)
    scene.alignments = lambda robot, k: [
        (n, perturbed(true_transform(scene, robot, n, k), [0.1, 0.0, 0.0]), SIGMA) for n in scene.robots if n != robot
    ]
    log_path, out_path = write_logs(tmp_path, scene)
    assert main(["evaluate", str(log_path), str(out_path)]) == 0
    table = capsys.readouterr().out
    assert "MOTA" in table and "team" in table and "a->b" in table and "NEES" in table
    assert main(["evaluate", str(log_path), str(out_path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["tracking"]["team"]["mota"] == pytest.approx(1.0)
    assert data["tracking"]["robots"]["b"]["idf1"] == pytest.approx(1.0)
    assert data["alignment"]["pooled"]["messages"] == 24
    assert data["alignment"]["pooled"]["translation_median"] == pytest.approx(0.1, abs=1e-6)
    assert len(data["alignment"]["series"]) == 24
    assert main(["evaluate", str(log_path), str(out_path), "--json", "--no-series"]) == 0
    assert "series" not in json.loads(capsys.readouterr().out)["alignment"]


def test_cli_reports_mismatch_as_error(tmp_path, capsys, builtin_cli):
    log_path, out_path = write_logs(tmp_path, Scene(frames=3, out_name="other"))
    assert main(["evaluate", str(log_path), str(out_path)]) == 1
    assert "does not belong" in capsys.readouterr().err


def test_tracks_of_robots_outside_the_scenario_are_rejected(tmp_path):
    # LogWriter and the reader already refuse such topics in files; a Log built in memory is checked too.
    from motlee_graph.io import read_log

    log_path, out_path = write_logs(tmp_path, Scene(frames=2))
    out = read_log(out_path)
    out.frames[0].tracks["z"] = Tracks("z", out.frames[0].stamp, ())
    with pytest.raises(LogMismatchError, match="/z/tracks"):
        evaluate(log_path, out)
