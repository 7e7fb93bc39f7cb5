"""The fast paths of log validation agree with the authoritative checks they stand in front of.

* ``_smallest_eigenvalue`` (closed form, 2x2 and 3x3) matches ``numpy.linalg.eigvalsh``;
* ``_plainly_psd`` never accepts a covariance that ``_check_covariances`` (eigvalsh) rejects, also right at its
  tolerance, and accepts the ordinary ones;
* ``plainly_valid`` (the writer's check of its own typed messages) never accepts a message that ``decode``
  rejects, and the writer still refuses what the reader would;
* ``parse_json`` (orjson where it agrees) gives what ``json.loads`` gives, or raises as it does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from motlee_graph.io import FrameAlignment, LogFormatError, LogWriter, Odometry, Pose, Scenario, Track, Tracks
from motlee_graph.io.codec import (
    _PSD_TOL,
    _check_covariances,
    _plainly_psd,
    _smallest_eigenvalue,
    decode,
    encode,
    parse_json,
    plainly_valid,
    topic_for,
)
from motlee_graph.io.messages import Detection, Detections

ROOT = Path(__file__).resolve().parent.parent
STAMP = 1_700_000_000.0


def random_matrices(rng: np.random.Generator, n: int, count: int) -> list[np.ndarray]:
    """Covariances of every kind the checks meet: PD, singular PSD, multiples of I, indefinite, asymmetric,
    over many scales."""
    out = []
    for k in range(count):
        a = rng.normal(size=(n, n))
        kind = k % 6
        if kind == 0:
            a = a @ a.T
        elif kind == 1:
            v = rng.normal(size=(n, 1))
            a = v @ v.T
        elif kind == 2:
            a = np.eye(n) * rng.uniform(0, 2)
        elif kind == 3:
            a = a @ a.T - np.eye(n) * rng.uniform(0, 3)
        elif kind == 4:
            a = a @ a.T
            a[0, 1] += rng.normal() * 10 ** rng.uniform(-9, -3)
        out.append(a * 10 ** rng.uniform(-8, 8))
    return out


def numpy_accepts(matrix: np.ndarray) -> bool:
    try:
        _check_covariances("/t", None, ["c"], [matrix.ravel().tolist()], len(matrix))
    except LogFormatError:
        return False
    return True


@pytest.mark.parametrize("n", [2, 3])
def test_closed_form_smallest_eigenvalue_matches_eigvalsh(n):
    rng = np.random.default_rng(n)
    for matrix in random_matrices(rng, n, 3000):
        expected = np.linalg.eigvalsh(0.5 * (matrix + matrix.T))[0]
        got = _smallest_eigenvalue(matrix.ravel().tolist(), n)
        assert abs(got - expected) <= 2e-8 * np.abs(matrix).max(), (matrix, got, expected)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_fast_psd_check_never_accepts_what_eigvalsh_rejects(n):
    rng = np.random.default_rng(10 + n)
    accepted = 0
    for matrix in random_matrices(rng, n, 3000):
        if _plainly_psd(matrix.ravel().tolist(), n):
            accepted += 1
            assert numpy_accepts(matrix), matrix
    assert accepted > 1000  # and it is a fast path: it takes most of the valid ones


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("factor", [0.2, 0.49, 0.51, 0.99, 1.01, 2.0])
def test_at_the_psd_tolerance_the_outcome_is_eigvalsh_s(n, factor):
    """A smallest eigenvalue of -factor * tolerance * scale: accepted below the tolerance, rejected beyond,
    whichever path decides."""
    rotation, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(n, n)))
    values = np.linspace(1.0, 0.5, n)
    values[-1] = 0.0
    scale = np.abs(rotation @ np.diag(values) @ rotation.T).max()  # the tolerance is relative to it
    values[-1] = -factor * _PSD_TOL * scale
    matrix = rotation @ np.diag(values) @ rotation.T
    matrix = 0.5 * (matrix + matrix.T)
    flat = matrix.ravel().tolist()
    if _plainly_psd(flat, n):
        assert factor < 0.5
    assert numpy_accepts(matrix) is (factor < 1.0)


def test_zero_and_huge_covariances_are_left_to_eigvalsh_or_accepted_as_it_would():
    assert _plainly_psd([0.0] * 9, 3) and _plainly_psd([0.0] * 4, 2)
    assert not _plainly_psd([1e200, 0.0, 0.0, 1e200], 2)  # squares would overflow: eigvalsh decides
    assert not _plainly_psd([0.0] * 16, 4)  # singular 4x4: eigvalsh decides (and accepts)
    assert numpy_accepts(np.zeros((4, 4)))


SCENARIO = Scenario(name="t", robots=("a", "b"), rate_hz=10.0, object_class="person")
NAN = float("nan")


def typed_messages() -> list:
    """Typed messages, valid and broken in every way the reader checks that a typed message can be."""
    good_pose, cov3, cov4 = Pose(1.0, 2.0, 0.5), np.diag([0.1, 0.2, 0.01]), np.eye(4) * 0.3
    indefinite3, indefinite4 = np.diag([0.1, -0.2, 0.01]), np.diag([1.0, 1.0, 1.0, -1.0])
    asymmetric3 = np.array([[0.1, 0.05, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]])
    track = Track("a.1", [1.0, 2.0], [0.1, 0.0], cov4)
    return [
        Odometry("a", STAMP, good_pose, cov3),
        Odometry("a", STAMP, good_pose, np.zeros((3, 3))),
        Odometry("a", STAMP, Pose(NAN, 0.0, 0.0), cov3),
        Odometry("a", NAN, good_pose, cov3),
        Odometry("a", STAMP, good_pose, indefinite3),
        Odometry("a", STAMP, good_pose, asymmetric3),
        Odometry("z", STAMP, good_pose, cov3),
        Odometry("a/b", STAMP, good_pose, cov3),
        Detections(
            "a", STAMP, (Detection("person", [1.0, 2.0], np.eye(2) * 0.1), Detection("cone", [3.0, 1.0], np.eye(2)))
        ),
        Detections("a", STAMP, (Detection("person", [1.0, NAN], np.eye(2)),)),
        Detections("a", STAMP, (Detection("person", [1.0, 2.0], [[1.0, 2.0], [2.0, 1.0]]),)),
        Detections("a", STAMP, (Detection(5, [1.0, 2.0], np.eye(2)),)),
        Tracks("a", STAMP, ()),
        Tracks("a", STAMP, (track, Track("a.2", [0.0, 0.0], [0.0, 0.0], np.zeros((4, 4))))),
        Tracks("a", STAMP, (Track("a.1", [1.0, 2.0], [0.1, 0.0], indefinite4),)),
        Tracks("a", STAMP, (Track("a.1", [1.0, 2.0], [NAN, 0.0], cov4),)),
        Tracks("a", STAMP, (Track(7, [1.0, 2.0], [0.1, 0.0], cov4),)),
        Tracks("b", STAMP, (Track("a.1", [1.0, 2.0], [0.1, 0.0], np.diag([1.0, 1.0, 1.0, 1.0 + 1e-3]) + 1e-3),)),
        FrameAlignment("a", "b", STAMP, good_pose, cov3),
        FrameAlignment("a", "b", STAMP, good_pose, np.zeros((3, 3))),
        FrameAlignment("a", "a", STAMP, good_pose, cov3),
        FrameAlignment("a", "z", STAMP, good_pose, cov3),
        FrameAlignment("a", "b", STAMP, Pose(0.0, float("inf"), 0.0), cov3),
        FrameAlignment("a", "b", STAMP, good_pose, indefinite3),
    ]


def test_the_writers_fast_check_accepts_only_what_decode_accepts():
    fast_accepted = decoded = 0
    for message in typed_messages():
        topic = topic_for(message)
        payload = encode(message)
        try:
            decode(topic, payload, SCENARIO)
            accepted = True
        except LogFormatError:
            accepted = False
        fast = plainly_valid(topic, message, payload, SCENARIO)
        assert not (fast and not accepted), message
        fast_accepted += fast
        decoded += accepted
    assert decoded == 8  # the valid ones above
    assert fast_accepted == 7  # all of them but the singular 4x4, which eigvalsh decides


def test_the_writer_refuses_exactly_what_the_reader_rejects(tmp_path):
    for index, message in enumerate(typed_messages()):
        topic = topic_for(message)
        try:
            decode(topic, encode(message), SCENARIO)
            expected = None
        except LogFormatError as error:
            expected = (error.field, error.reason)
        with LogWriter(tmp_path / f"{index}.mcap") as writer:
            writer.write(SCENARIO)
            try:
                writer.write(message)
                got = None
            except LogFormatError as error:
                got = (error.field, error.reason)
        assert got == expected, message


EDGE_PAYLOADS = [
    b'{"x": NaN}',
    b'{"x": -Infinity}',
    b'{"x": 1e400}',
    b'{"x": 18446744073709551616}',
    b'{"x": -9223372036854775809}',
    b'{"x": 9223372036854775807, "y": -0, "z": 1E2}',
    b'{"x": 0.1, "x": 0.2}',
    b'{"id": "\\ud800"}',
    '{"x": 1.5}'.encode("utf-16"),
    b'\xef\xbb\xbf{"x": 1}',
    b'{"x": 1.0000000000000002, "y": 2.2250738585072014e-308, "z": 5e-324, "w": 1.7976931348623157e308}',
]


@pytest.mark.parametrize("payload", EDGE_PAYLOADS)
def test_parse_json_is_json_loads(payload):
    try:
        expected = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as error:
        with pytest.raises(type(error)):
            parse_json(payload)
        return
    got = parse_json(payload)
    assert repr(got) == repr(expected)  # repr: NaN, -0.0 and int-versus-float count


@pytest.mark.parametrize("log", ["mobile", "static"])
def test_parse_json_reads_the_bundled_logs_as_json_loads_does(log):
    with open(ROOT / "data" / f"{log}.mcap", "rb") as stream:
        records = make_reader(stream).iter_messages(log_time_order=False)
        payloads = [message.data for index, (_, _, message) in enumerate(records) if index % 4 == 0]
    assert len(payloads) > 1000  # every fourth message, all topics
    assert all(repr(parse_json(p)) == repr(json.loads(p)) for p in payloads)
