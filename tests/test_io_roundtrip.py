"""What the project writes: it reads back equal, conforms to the shipped JSON Schemas, and a plain ``mcap`` +
``json`` reader (no motlee_graph code) can read it."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from motlee_graph.io import (
    SCHEMA_NAMES,
    Detection,
    Detections,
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
    read_log,
    stamp_to_ns,
    topic_for,
)

BASE = 1_712_345_678.123456  # Unix seconds: not exact to the nanosecond
RATE = 15.0
ROBOTS = ("r1", "r2", "r3")


def spd(n: int, rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + 0.1 * np.eye(n)


def stamp(k: int) -> float:
    return BASE + k / RATE


def all_messages(frames: int = 4, seed: int = 7, scenario: Scenario | None = None) -> list:
    """Every message type of the spec, inputs and outputs, with random values, in time order."""
    rng = np.random.default_rng(seed)
    messages = [
        scenario
        or Scenario(
            name="round trip",
            robots=ROBOTS,
            rate_hz=RATE,
            object_class="person",
            links=(("r1", "r2"), ("r2", "r3")),
            landmark_class="cone",
            initial_alignment={r: Pose(*rng.normal(size=3)) for r in ROBOTS},
        )
    ]
    for k in range(frames):
        t = stamp(k)
        for robot in ROBOTS:
            messages.append(Odometry(robot, t, Pose(*rng.normal(size=3)), spd(3, rng) if k else np.zeros((3, 3))))
            detections = tuple(
                Detection(("person", "cone")[n % 2], rng.normal(size=2), spd(2, rng)) for n in range(k % 3)
            )
            messages.append(Detections(robot, t, detections))
        messages.append(GroundTruthPoses(t, {r: Pose(*rng.normal(size=3)) for r in ROBOTS}))
        objects = (
            GroundTruthObject("p1", "person", rng.normal(size=2), ("r1", "r3")),
            GroundTruthObject("c1", "cone", rng.normal(size=2), ()),
            GroundTruthObject("r2", "robot", rng.normal(size=2), ("r1",)),
        )
        messages.append(GroundTruthObjects(t, objects))
        for robot in ROBOTS:
            tracks = tuple(
                Track(f"{robot}-{n}", rng.normal(size=2), rng.normal(size=2), spd(4, rng)) for n in range(k % 2 + 1)
            )
            messages.append(Tracks(robot, t, tracks))
        if k % 2 == 0:
            for robot, neighbor in (("r1", "r2"), ("r2", "r1"), ("r2", "r3"), ("r3", "r2")):
                messages.append(FrameAlignment(robot, neighbor, t, Pose(*rng.normal(size=3)), spd(3, rng)))
    return messages


def write(path: Path, messages) -> Path:
    with LogWriter(path) as writer:
        for message in messages:
            writer.write(message)
    return path


def flatten(log) -> list:
    out = []
    for frame in log.frames:
        out += list(frame.odometry.values()) + list(frame.detections.values())
        out += [m for m in (frame.groundtruth_poses, frame.groundtruth_objects) if m is not None]
        out += list(frame.tracks.values()) + list(frame.alignments)
    return out


def assert_same(a, b, path: str = "message") -> None:
    """Field-by-field equality, exact: floats survive JSON exactly (repr round trip)."""
    assert type(a) is type(b), path
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.shape == b.shape, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, Mapping):
        assert set(a) == set(b), path
        for key in a:
            assert_same(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), path
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{index}]")
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def sort_key(message):
    return (topic_for(message), message.stamp)


# ------------------------------------------------------------------------------------------ round trip


def test_every_message_type_reads_back_equal(tmp_path):
    messages = all_messages()
    log = read_log(write(tmp_path / "all.mcap", messages))
    assert_same(log.scenario, messages[0], "scenario")
    got = sorted(flatten(log), key=sort_key)
    want = sorted(messages[1:], key=sort_key)
    assert len(got) == len(want)
    for index, (a, b) in enumerate(zip(got, want, strict=True)):
        assert_same(a, b, f"{topic_for(b)}#{index}")
    assert len(log.frames) == 4 and log.rejections == [] and not log.ignored_topics
    assert log.has_groundtruth
    # spot checks of the values that matter most
    assert log.frames[1].tracks["r2"].tracks[0].id == "r2-0"
    assert log.frames[2].detections["r3"].detections[1].class_name == "cone"
    assert log.frames[0].groundtruth_objects.objects[1].observed_by == ()
    assert [a.neighbor for a in log.frames[2].alignments] == ["r2", "r1", "r3", "r2"]


def test_scenario_nulls_round_trip(tmp_path):
    scenario = Scenario(name="nulls", robots=ROBOTS, rate_hz=RATE, object_class="robot")
    log = read_log(write(tmp_path / "nulls.mcap", all_messages(frames=1, scenario=scenario)))
    assert_same(log.scenario, scenario)
    assert log.scenario.links is None and log.scenario.initial_alignment is None


def test_scenario_only_log(tmp_path):
    scenario = Scenario(name="empty", robots=("a",), rate_hz=1.0, object_class="person")
    log = read_log(write(tmp_path / "empty.mcap", [scenario]))
    assert log.scenario == scenario and log.frames == []


def test_initial_alignment_round_trip_gives_the_same_transform(tmp_path):
    messages = all_messages(frames=1)
    log = read_log(write(tmp_path / "a.mcap", messages))
    want = messages[0].initial_transform("r1", "r3")
    got = log.scenario.initial_transform("r1", "r3")
    assert got.equals(want, 0.0)


# ------------------------------------------------------------------------------------------ schema conformance


def shipped_schema(name: str) -> dict:
    return json.loads(resources.files("motlee_graph").joinpath("schemas", f"{name}.json").read_text())


@pytest.mark.parametrize("name", SCHEMA_NAMES)
def test_shipped_schemas_are_valid_and_named(name):
    schema = shipped_schema(name)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$id"] == schema["title"] == f"motlee_graph.{name}"


def raw_messages(path: Path):
    """(schema, channel, message, payload) from a plain mcap reader, with json.loads, in file order."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            yield schema, channel, message, json.loads(message.data)


def test_everything_written_validates_against_its_shipped_schema(tmp_path):
    path = write(tmp_path / "all.mcap", all_messages())
    validators = {name: jsonschema.Draft202012Validator(shipped_schema(name)) for name in SCHEMA_NAMES}
    seen = set()
    for schema, channel, _message, payload in raw_messages(path):
        name = schema.name.removeprefix("motlee_graph.")
        errors = list(validators[name].iter_errors(payload))
        assert errors == [], f"{channel.topic}: {errors[0].message}"
        assert json.loads(schema.data) == shipped_schema(name)  # the file carries the shipped schema
        seen.add(name)
    assert seen == set(SCHEMA_NAMES)


# ------------------------------------------------------------------------------------------ plain mcap reader


def expected_schema(topic: str) -> str:
    if topic == "/scenario":
        return "Scenario"
    if topic.startswith("/groundtruth/"):
        return {"poses": "GroundTruthPoses", "objects": "GroundTruthObjects"}[topic.split("/")[2]]
    kind = topic.split("/")[2]
    return {"odometry": "Odometry", "detections": "Detections", "tracks": "Tracks", "alignment": "FrameAlignment"}[kind]


def test_a_plain_mcap_and_json_reader_can_read_what_the_project_writes(tmp_path):
    path = write(tmp_path / "all.mcap", all_messages())
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        records = list(reader.iter_messages())  # log-time order, as a generic tool would read
    topics = {channel.topic for channel in summary.channels.values()}
    assert topics == {
        "/scenario",
        *(f"/{r}/{kind}" for r in ROBOTS for kind in ("odometry", "detections", "tracks")),
        "/groundtruth/poses",
        "/groundtruth/objects",
        "/r1/alignment/r2",
        "/r2/alignment/r1",
        "/r2/alignment/r3",
        "/r3/alignment/r2",
    }
    first_schema, first_channel, first_message = records[0]
    assert first_schema.name == "motlee_graph.Scenario"
    assert first_channel.topic == "/scenario"
    scenario = json.loads(first_message.data)
    assert scenario["version"] == 1 and scenario["robots"] == list(ROBOTS)
    assert first_message.log_time == first_message.publish_time == round(stamp(0) * 1e9)
    assert sum(1 for _, c, _ in records if c.topic == "/scenario") == 1
    for schema, channel, message in records:
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        assert schema.name == f"motlee_graph.{expected_schema(channel.topic)}"
        payload = json.loads(message.data)
        if channel.topic != "/scenario":
            assert message.log_time == message.publish_time == round(payload["stamp"] * 1e9)
    log_times = [m.log_time for _, _, m in records]
    assert log_times == sorted(log_times)


def test_file_order_is_time_order_with_scenario_first(tmp_path):
    path = write(tmp_path / "all.mcap", all_messages())
    records = list(raw_messages(path))
    assert records[0][1].topic == "/scenario"
    log_times = [m.log_time for _, _, m, _ in records]
    assert log_times == sorted(log_times)


def test_no_nan_or_infinity_tokens_in_the_file(tmp_path):
    path = write(tmp_path / "all.mcap", all_messages())
    for _schema, _channel, message, _payload in raw_messages(path):
        json.loads(message.data, parse_constant=lambda token: pytest.fail(f"non-finite token {token}"))


def test_stamp_to_ns_rounds():
    assert stamp_to_ns(BASE) == round(BASE * 1e9)
    assert stamp_to_ns(0.0000000016) == 2
    assert stamp_to_ns(1.0) == 1_000_000_000


# ------------------------------------------------------------------------------------------ what the writer refuses


def scenario() -> Scenario:
    return Scenario(name="w", robots=("a", "b"), rate_hz=10.0, object_class="person")


def odometry(robot: str, t: float, cov=None) -> Odometry:
    return Odometry(robot, t, Pose(0.0, 0.0, 0.0), np.eye(3) if cov is None else cov)


def test_writer_refuses_unknown_robot(tmp_path):
    with LogWriter(tmp_path / "w.mcap") as writer:
        writer.write(scenario())
        with pytest.raises(LogFormatError) as info:
            writer.write(odometry("z", BASE))
    assert (info.value.topic, info.value.field) == ("/z/odometry", "<topic>")


def test_writer_refuses_non_finite(tmp_path):
    with LogWriter(tmp_path / "w.mcap") as writer:
        writer.write(scenario())
        with pytest.raises(LogFormatError) as info:
            writer.write(Odometry("a", BASE, Pose(float("nan"), 0.0, 0.0), np.eye(3)))
    assert info.value.field == "pose.x"


def test_writer_refuses_non_psd_covariance(tmp_path):
    with LogWriter(tmp_path / "w.mcap") as writer:
        writer.write(scenario())
        with pytest.raises(LogFormatError, match="positive semi-definite"):
            writer.write(odometry("a", BASE, -np.eye(3)))


def test_writer_refuses_bad_scenario(tmp_path):
    with LogWriter(tmp_path / "w.mcap") as writer:
        with pytest.raises(LogFormatError) as info:
            writer.write(Scenario(name="w", robots=("a",), rate_hz=10.0, object_class="person", links=(("a", "b"),)))
    assert info.value.field == "links[0][1]"


def test_writer_refuses_stamps_going_backwards(tmp_path):
    with LogWriter(tmp_path / "w.mcap") as writer:
        writer.write(scenario())
        writer.write(odometry("a", BASE + 1.0))
        with pytest.raises(ValueError, match="backwards"):
            writer.write(odometry("a", BASE + 0.5))
        with pytest.raises(ValueError, match="older than a message already written"):
            writer.write(odometry("b", BASE + 0.5))
        writer.write(odometry("b", BASE + 1.0 - 0.0005))  # the same frame, within 1 ms
    assert len(read_log(tmp_path / "w.mcap").frames) == 1


def test_writer_needs_one_scenario_first(tmp_path):
    with LogWriter(tmp_path / "w.mcap") as writer:
        with pytest.raises(ValueError, match="write /scenario before"):
            writer.write(odometry("a", BASE))
        writer.write(scenario())
        with pytest.raises(ValueError, match="twice"):
            writer.write(scenario())


def test_a_refused_message_leaves_a_valid_log(tmp_path):
    path = tmp_path / "w.mcap"
    with LogWriter(path) as writer:
        writer.write(scenario())
        with pytest.raises(LogFormatError):
            writer.write(odometry("z", BASE))
        writer.write(odometry("a", BASE + 0.1))
    log = read_log(path)
    assert [set(f.odometry) for f in log.frames] == [{"a"}]
    with path.open("rb") as stream:
        first = next(iter(make_reader(stream).iter_messages(log_time_order=False)))
    assert first[1].topic == "/scenario" and first[2].log_time == round((BASE + 0.1) * 1e9)


def test_writer_refuses_after_close(tmp_path):
    writer = LogWriter(tmp_path / "w.mcap")
    writer.write(scenario())
    writer.close()
    with pytest.raises(ValueError, match="closed"):
        writer.write(odometry("a", BASE))


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_compressions(tmp_path, compression):
    path = tmp_path / f"{compression}.mcap"
    with LogWriter(path, compression=compression) as writer:
        for message in all_messages(frames=2):
            writer.write(message)
    assert len(read_log(path).frames) == 2


def test_a_wrongly_shaped_message_array_names_the_message_and_field():
    with pytest.raises(ValueError, match=r"Odometry of r1 at stamp 2\.5: covariance: expected shape \(3, 3\)"):
        Odometry("r1", 2.5, Pose(0.0, 0.0, 0.0), np.eye(2))
    with pytest.raises(ValueError, match=r"track r0\.7: velocity: expected shape \(2,\), got shape \(3,\)"):
        Track("r0.7", np.zeros(2), np.zeros(3), np.eye(4))
    with pytest.raises(ValueError, match=r"alignment of r0 to r2 at stamp 1\.0: covariance: expected numbers"):
        FrameAlignment("r0", "r2", 1.0, Pose(0.0, 0.0, 0.0), [["x"] * 3] * 3)
