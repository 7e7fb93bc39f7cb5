"""Every rejection the log spec requires of a reader, one test each: the error names topic, stamp and field."""

from __future__ import annotations

import json
import pickle

import pytest
from conftest import BASE_STAMP, RATE_HZ, diag, pose

from motlee_graph.io import LogFormatError, LogReader, read_log

T0, T1, T2 = (BASE_STAMP + k / RATE_HZ for k in range(3))


def rejected(path, topic: str, stamp: float | None, field: str, **kwargs) -> LogFormatError:
    """Read ``path`` strictly, expect one LogFormatError naming ``topic``, ``stamp`` (within 1 ms) and
    ``field``, both as attributes and in the message text."""
    with pytest.raises(LogFormatError) as info:
        read_log(path, **kwargs)
    error = info.value
    assert error.topic == topic, str(error)
    assert error.field == field, str(error)
    text = str(error)
    assert text.startswith(topic), text
    assert f"field '{field}'" in text
    if stamp is None:
        assert error.stamp is None, text
    else:
        assert error.stamp == pytest.approx(stamp, abs=1e-3), text
        assert f"at stamp {error.stamp:.9f}" in text
    return error


# ------------------------------------------------------------------------------------------ /scenario


def test_missing_scenario(raw_log):
    log = raw_log()
    log.records = [r for r in log.records if r.topic != "/scenario"]
    error = rejected(log.write(), "/scenario", T0, "<message>")
    assert "no /scenario" in str(error)


def test_missing_scenario_is_an_error_even_when_lenient(raw_log):
    log = raw_log()
    log.records = [r for r in log.records if r.topic != "/scenario"]
    with pytest.raises(LogFormatError, match="no /scenario"):
        read_log(log.write(), lenient=True)


@pytest.mark.parametrize("version", [2, 0, "1", True, None])
def test_unknown_version(raw_log, version):
    log = raw_log()
    log.find("/scenario").data["version"] = version
    error = rejected(log.write(), "/scenario", T0, "version")
    assert "version" in error.reason


def test_missing_version(raw_log):
    log = raw_log()
    del log.find("/scenario").data["version"]
    rejected(log.write(), "/scenario", T0, "version")


def test_second_scenario(raw_log):
    log = raw_log()
    log.add("/scenario", log.find("/scenario").data, T2)
    rejected(log.write(), "/scenario", T2, "<message>")


def test_scenario_not_first(raw_log):
    log = raw_log()
    log.records.insert(0, log.records.pop(1))  # alpha's first odometry before /scenario
    rejected(log.write(), "/scenario", T0, "<message>")


def test_scenario_log_time_must_be_first_frame_stamp(raw_log):
    log = raw_log()
    log.find("/scenario").log_time = 0
    rejected(log.write(), "/scenario", 0.0, "<log_time>")


def test_scenario_log_time_within_one_millisecond_is_accepted(raw_log):
    log = raw_log()
    log.find("/scenario").log_time += 900_000
    assert read_log(log.write()).scenario.name == "tiny"


def test_scenario_invalid_json(raw_log):
    log = raw_log()
    log.find("/scenario").data = b'{"version": 1, "name": '
    rejected(log.write(), "/scenario", T0, "<json>")


# ------------------------------------------------------------------------------------------ non-finite numbers


@pytest.mark.parametrize(
    ("topic", "frame", "path", "value", "field"),
    [
        ("/alpha/odometry", 1, ("pose", "x"), float("nan"), "pose.x"),
        ("/bravo/odometry", 2, ("pose", "theta"), float("inf"), "pose.theta"),
        ("/charlie/odometry", 0, ("covariance", 4), float("-inf"), "covariance[4]"),
        ("/alpha/detections", 1, ("detections", 0, "position", 1), float("nan"), "detections[0].position[1]"),
        ("/alpha/detections", 2, ("detections", 1, "covariance", 3), float("inf"), "detections[1].covariance[3]"),
        ("/groundtruth/poses", 1, ("poses", "bravo", "y"), float("nan"), "poses.bravo.y"),
        ("/groundtruth/objects", 0, ("objects", 0, "position", 0), float("nan"), "objects[0].position[0]"),
        ("/alpha/tracks", 1, ("tracks", 0, "velocity", 0), float("nan"), "tracks[0].velocity[0]"),
        ("/alpha/tracks", 1, ("tracks", 0, "covariance", 15), float("inf"), "tracks[0].covariance[15]"),
        ("/alpha/alignment/bravo", 2, ("transform", "theta"), float("nan"), "transform.theta"),
        ("/alpha/alignment/bravo", 0, ("covariance", 0), float("inf"), "covariance[0]"),
    ],
)
def test_non_finite_number(raw_log, topic, frame, path, value, field):
    log = raw_log(outputs=True)
    record = log.find(topic, frame)
    target = record.data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    assert b"NaN" in json.dumps(record.data).encode() or b"Infinity" in json.dumps(record.data).encode()
    rejected(log.write(), topic, (T0, T1, T2)[frame], field)


def test_non_finite_stamp_is_named_by_log_time(raw_log):
    log = raw_log()
    log.find("/bravo/odometry", 1).data["stamp"] = float("nan")
    rejected(log.write(), "/bravo/odometry", T1, "stamp")


def test_non_finite_scenario_field(raw_log):
    log = raw_log()
    log.find("/scenario").data["initial_alignment"]["bravo"]["x"] = float("inf")
    rejected(log.write(), "/scenario", T0, "initial_alignment.bravo.x")


def test_integer_beyond_float_range_is_non_finite(raw_log):
    log = raw_log()
    log.find("/alpha/odometry", 1).data = (
        b'{"stamp": %r, "pose": {"x": 1%s, "y": 0, "theta": 0}, "covariance": [0,0,0,0,0,0,0,0,0]}' % (T1, b"0" * 400)
    )
    rejected(log.write(), "/alpha/odometry", T1, "pose.x")


# ------------------------------------------------------------------------------------------ covariances

ASYMMETRIC_3 = [0.01, 0.005, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001]
NOT_PSD_3 = diag(0.01, -0.02, 0.001)
ASYMMETRIC_4 = [1.0, 0.5, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]  # [0][1] != [1][0]
NOT_PSD_2 = [1.0, 2.0, 2.0, 1.0]  # eigenvalues 3 and -1
NOT_PSD_4 = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 3.0, 0, 0, 3.0, 1.0]


@pytest.mark.parametrize(
    ("topic", "frame", "index", "key", "value", "field"),
    [
        ("/bravo/odometry", 1, None, "covariance", ASYMMETRIC_3, "covariance"),
        ("/alpha/detections", 2, 1, "covariance", [0.3, 0.1, 0.2, 0.3], "detections[1].covariance"),
        ("/alpha/tracks", 1, 0, "covariance", ASYMMETRIC_4, "tracks[0].covariance"),
        ("/alpha/alignment/bravo", 2, None, "covariance", ASYMMETRIC_3, "covariance"),
    ],
)
def test_covariance_not_symmetric(raw_log, topic, frame, index, key, value, field):
    log = raw_log(outputs=True)
    data = log.find(topic, frame).data
    target = data if index is None else data[next(k for k in ("detections", "tracks") if k in data)][index]
    target[key] = value
    error = rejected(log.write(), topic, (T0, T1, T2)[frame], field)
    assert "not symmetric" in error.reason


@pytest.mark.parametrize(
    ("topic", "frame", "index", "key", "value", "field"),
    [
        ("/charlie/odometry", 2, None, "covariance", NOT_PSD_3, "covariance"),
        ("/bravo/detections", 1, 0, "covariance", NOT_PSD_2, "detections[0].covariance"),
        ("/alpha/tracks", 0, 0, "covariance", NOT_PSD_4, "tracks[0].covariance"),
        ("/alpha/alignment/bravo", 1, None, "covariance", NOT_PSD_3, "covariance"),
    ],
)
def test_covariance_not_positive_semidefinite(raw_log, topic, frame, index, key, value, field):
    log = raw_log(outputs=True)
    data = log.find(topic, frame).data
    target = data if index is None else data[next(k for k in ("detections", "tracks") if k in data)][index]
    target[key] = value
    error = rejected(log.write(), topic, (T0, T1, T2)[frame], field)
    assert "positive semi-definite" in error.reason


def test_zero_covariance_is_accepted(raw_log):
    log = raw_log()
    log.find("/alpha/odometry", 1).data["covariance"] = [0.0] * 9
    assert read_log(log.write()).frames[1].odometry["alpha"].covariance.sum() == 0.0


def test_more_detections_than_the_documented_limit(raw_log):
    from motlee_graph.io.codec import MAX_DETECTIONS

    log = raw_log()
    data = log.find("/bravo/detections", 1).data
    data["detections"] = data["detections"][:1] * (MAX_DETECTIONS + 1)
    error = rejected(log.write(), "/bravo/detections", T1, "detections")
    assert f"at most {MAX_DETECTIONS}" in error.reason
    data["detections"] = data["detections"][:MAX_DETECTIONS]
    assert len(read_log(log.write()).frames[1].detections["bravo"].detections) == MAX_DETECTIONS


# ------------------------------------------------------------------------------------------ time order


def test_stamp_goes_backwards_on_a_topic(raw_log):
    log = raw_log()
    record = log.find("/bravo/odometry", 2)
    record.data["stamp"] = T1 - 0.05
    record.log_time = round((T1 - 0.05) * 1e9)
    error = rejected(log.write(), "/bravo/odometry", T1 - 0.05, "stamp")
    assert "backwards" in error.reason


def test_stamps_going_backwards_are_not_sorted_away(raw_log):
    """log_time agrees with the stamp, so a log-time-ordered read would hide the disorder."""
    log = raw_log()
    late = log.find("/alpha/detections", 1)
    log.records.remove(late)
    log.records.append(late)  # after frame 2, with its own (frame-1) log_time
    error = rejected(log.write(), "/alpha/detections", T1, "stamp")
    assert "backwards" in error.reason


def test_message_older_than_the_frame_across_topics(raw_log):
    log = raw_log()
    record = log.find("/groundtruth/objects", 1)
    record.data["stamp"] = T0
    record.log_time = round(T0 * 1e9)
    error = rejected(log.write(), "/groundtruth/objects", T0, "stamp")
    assert "older than the frame" in error.reason


def test_log_time_must_match_stamp(raw_log):
    log = raw_log()
    log.find("/charlie/detections", 1).log_time += 2_000_000  # 2 ms
    rejected(log.write(), "/charlie/detections", T1, "<log_time>")


def test_publish_time_must_match_stamp(raw_log):
    log = raw_log()
    log.find("/charlie/detections", 1).publish_time = 0
    rejected(log.write(), "/charlie/detections", T1, "<publish_time>")


def test_stamps_match_within_one_millisecond(raw_log):
    log = raw_log()
    record = log.find("/bravo/odometry", 1)
    record.data["stamp"] = T1 + 0.0004
    record.log_time += 700_000
    record.publish_time = record.log_time - 300_000
    frames = read_log(log.write()).frames
    assert len(frames) == 3
    assert set(frames[1].odometry) == {"alpha", "bravo", "charlie"}
    assert frames[1].odometry["bravo"].stamp == T1 + 0.0004


def test_two_messages_on_a_topic_in_one_frame(raw_log):
    log = raw_log()
    record = log.find("/alpha/odometry", 1)
    log.records.insert(log.records.index(record) + 1, type(record)(record.topic, record.data, record.log_time))
    rejected(log.write(), "/alpha/odometry", T1, "<message>")


# ------------------------------------------------------------------------------------------ robot names


def test_unknown_robot_in_topic_name(raw_log):
    log = raw_log()
    odometry = log.find("/alpha/odometry", 1)
    log.records.insert(log.records.index(odometry), type(odometry)("/delta/odometry", odometry.data, odometry.log_time))
    rejected(log.write(), "/delta/odometry", T1, "<topic>")


def test_unknown_robot_in_groundtruth_poses(raw_log):
    log = raw_log()
    log.find("/groundtruth/poses", 2).data["poses"]["delta"] = pose(0.0, 0.0, 0.0)
    rejected(log.write(), "/groundtruth/poses", T2, "poses.delta")


def test_unknown_robot_in_observed_by(raw_log):
    log = raw_log()
    log.find("/groundtruth/objects", 1).data["objects"][0]["observed_by"] = ["alpha", "delta"]
    rejected(log.write(), "/groundtruth/objects", T1, "objects[0].observed_by[1]")


def test_unknown_robot_in_links(raw_log):
    log = raw_log()
    log.find("/scenario").data["links"] = [["alpha", "bravo"], ["delta", "charlie"]]
    rejected(log.write(), "/scenario", T0, "links[1][0]")


def test_link_to_itself(raw_log):
    log = raw_log()
    log.find("/scenario").data["links"] = [["alpha", "alpha"]]
    rejected(log.write(), "/scenario", T0, "links[0]")


def test_unknown_robot_in_initial_alignment(raw_log):
    log = raw_log()
    log.find("/scenario").data["initial_alignment"]["delta"] = pose(0.0, 0.0, 0.0)
    rejected(log.write(), "/scenario", T0, "initial_alignment.delta")


def test_unknown_robot_as_alignment_neighbor(raw_log):
    log = raw_log(outputs=True)
    record = log.find("/alpha/alignment/bravo", 1)
    record.topic = "/alpha/alignment/delta"
    record.data["neighbor"] = "delta"
    rejected(log.write(), "/alpha/alignment/delta", T1, "<topic>")


def test_alignment_neighbor_field_must_match_topic(raw_log):
    log = raw_log(outputs=True)
    log.find("/alpha/alignment/bravo", 1).data["neighbor"] = "charlie"
    rejected(log.write(), "/alpha/alignment/bravo", T1, "neighbor")


def test_alignment_to_itself(raw_log):
    log = raw_log(outputs=True)
    record = log.find("/alpha/alignment/bravo", 0)
    record.topic = "/alpha/alignment/alpha"
    record.data["neighbor"] = "alpha"
    rejected(log.write(), "/alpha/alignment/alpha", T0, "<topic>")


def test_robot_name_with_slash(raw_log):
    log = raw_log(robots=("alpha", "bravo"))
    log.find("/scenario").data["robots"] = ["alpha", "bravo", "x/y"]
    rejected(log.write(), "/scenario", T0, "robots[2]")


# ------------------------------------------------------------------------------------------ schema violations


@pytest.mark.parametrize(
    ("topic", "frame", "edit", "field"),
    [
        # missing fields
        ("/alpha/odometry", 1, lambda d: d.pop("covariance"), "covariance"),
        ("/alpha/odometry", 0, lambda d: d["pose"].pop("theta"), "pose.theta"),
        ("/bravo/detections", 2, lambda d: d["detections"][0].pop("class"), "detections[0].class"),
        ("/groundtruth/objects", 1, lambda d: d["objects"][0].pop("observed_by"), "objects[0].observed_by"),
        ("/alpha/tracks", 1, lambda d: d["tracks"][0].pop("velocity"), "tracks[0].velocity"),
        ("/alpha/alignment/bravo", 1, lambda d: d.pop("transform"), "transform"),
        ("/scenario", 0, lambda d: d.pop("object_class"), "object_class"),
        # wrong types
        ("/alpha/odometry", 2, lambda d: d["pose"].update(x="1.0"), "pose.x"),
        ("/charlie/detections", 1, lambda d: d.update(detections={"class": "person"}), "detections"),
        ("/groundtruth/poses", 2, lambda d: d["poses"].update(alpha=[0, 0, 0]), "poses.alpha"),
        ("/alpha/tracks", 2, lambda d: d["tracks"][0].update(id=7), "tracks[0].id"),
        ("/scenario", 0, lambda d: d.update(robots="alpha"), "robots"),
        ("/scenario", 0, lambda d: d.update(rate_hz=-10.0), "rate_hz"),
        ("/alpha/odometry", 1, lambda d: d["covariance"].__setitem__(0, True), "covariance[0]"),
        # wrong array lengths
        ("/bravo/odometry", 1, lambda d: d["covariance"].pop(), "covariance"),
        ("/alpha/detections", 0, lambda d: d["detections"][0]["position"].append(0.0), "detections[0].position"),
        ("/alpha/detections", 1, lambda d: d["detections"][1]["covariance"].append(0.0), "detections[1].covariance"),
        ("/alpha/tracks", 0, lambda d: d["tracks"][0].update(covariance=diag(1, 1, 1)), "tracks[0].covariance"),
        ("/alpha/alignment/bravo", 2, lambda d: d.update(covariance=diag(1, 1)), "covariance"),
        ("/scenario", 0, lambda d: d["links"][0].append("charlie"), "links[0]"),
    ],
)
def test_schema_violation_names_the_field(raw_log, topic, frame, edit, field):
    log = raw_log(outputs=True)
    edit(log.find(topic, frame).data)
    rejected(log.write(), topic, (T0, T1, T2)[frame], field)


def test_missing_stamp_is_named_by_log_time(raw_log):
    log = raw_log()
    del log.find("/charlie/odometry", 2).data["stamp"]
    rejected(log.write(), "/charlie/odometry", T2, "stamp")


def test_message_that_is_not_an_object(raw_log):
    log = raw_log()
    log.find("/alpha/detections", 1).data = [1, 2, 3]
    rejected(log.write(), "/alpha/detections", T1, "<message>")


# ------------------------------------------------------------------------------------------ channels


def test_schema_that_does_not_match_topic(raw_log):
    log = raw_log()
    log.find("/bravo/odometry", 0).schema = "motlee_graph.Detections"
    error = rejected(log.write(), "/bravo/odometry", T0, "<schema>")
    assert "motlee_graph.Odometry" in error.reason


def test_schema_name_without_prefix(raw_log):
    log = raw_log()
    log.find("/scenario").schema = "Scenario"
    rejected(log.write(), "/scenario", T0, "<schema>")


def test_channel_without_schema(raw_log):
    log = raw_log()
    log.find("/alpha/detections", 0).schema = ""
    rejected(log.write(), "/alpha/detections", T0, "<schema>")


def test_schema_encoding_must_be_jsonschema(raw_log):
    log = raw_log()
    log.find("/alpha/detections", 0).schema_encoding = "protobuf"
    rejected(log.write(), "/alpha/detections", T0, "<schema>")


def test_message_encoding_must_be_json(raw_log):
    log = raw_log()
    log.find("/charlie/odometry", 0).message_encoding = "cbor"
    rejected(log.write(), "/charlie/odometry", T0, "<message_encoding>")


@pytest.mark.parametrize("payload", [b'{"stamp": 1700000000.1, "pose": ', b"\xff\xfe{}", b""])
def test_invalid_json(raw_log, payload):
    log = raw_log()
    log.find("/bravo/detections", 1).data = payload
    rejected(log.write(), "/bravo/detections", T1, "<json>")


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "junk.mcap"
    path.write_bytes(b"this is not an mcap file at all, just some text")
    with pytest.raises(LogFormatError, match="not a readable MCAP file"):
        read_log(path)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path / "absent.mcap")


def test_log_format_error_pickles():
    error = LogFormatError("/alpha/odometry", T1, "pose.x", "non-finite number")
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.topic, copy.stamp, copy.field, copy.reason, str(copy)) == (
        error.topic,
        error.stamp,
        error.field,
        error.reason,
        str(error),
    )


def test_reader_iterates_lazily_and_strictly(raw_log):
    """LogReader (not only read_log) raises at the bad message, after yielding the good ones before it."""
    log = raw_log()
    log.find("/bravo/odometry", 1).data["pose"]["y"] = float("nan")
    seen = []
    with pytest.raises(LogFormatError) as info:
        for message in LogReader(log.write()):
            seen.append(message)
    assert info.value.field == "pose.y"
    assert len(seen) == 6 + 2 + 2  # frame 0 (robots and ground truth), then alpha's frame-1 messages


def test_streaming_reader_rejects_message_older_than_the_frame(raw_log):
    """Not only read_log: LogReader itself refuses a log whose topics are each in order but interleave badly."""
    log = raw_log()
    alignment = {"stamp": T0, "neighbor": "bravo", "transform": pose(0, 0, 0), "covariance": diag(1, 1, 1)}
    late = log.add("/alpha/alignment/bravo", alignment, T0)  # its topic's only message, in frame 2
    log.records.remove(late)
    log.records.insert(log.records.index(log.find("/alpha/odometry", 2)) + 1, late)
    with pytest.raises(LogFormatError) as info:
        list(LogReader(log.write()))
    assert (info.value.topic, info.value.field) == ("/alpha/alignment/bravo", "stamp")
    assert info.value.stamp == pytest.approx(T0, abs=1e-3) and "older than the frame" in info.value.reason


def test_truncated_file(raw_log):
    path = raw_log().write()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogFormatError, match="not a readable MCAP file"):
        read_log(path)
