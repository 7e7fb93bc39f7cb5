"""Conversion between the spec's JSON dictionaries and the typed messages, with validation.

Every check the spec requires of a reader lives here, and each failure raises :class:`LogFormatError`
naming the topic, the stamp and the field (as a JSON path such as ``detections[2].covariance``).
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import jsonschema
import numpy as np
import orjson

from ..config.loader import MAX_MAGNITUDE
from ._fastschema import compile_schema
from .messages import (
    LOG_FORMAT_VERSION,
    Detection,
    Detections,
    FrameAlignment,
    GroundTruthObject,
    GroundTruthObjects,
    GroundTruthPoses,
    Odometry,
    Pose,
    Scenario,
    Track,
    Tracks,
)

__all__ = [
    "MAX_DETECTIONS",
    "SCHEMA_NAMES",
    "LogFormatError",
    "TopicKind",
    "classify_topic",
    "decode",
    "encode",
    "load_schema",
    "parse_json",
    "plainly_valid",
    "topic_for",
]

SCHEMA_NAMES = (
    "Scenario",
    "Odometry",
    "Detections",
    "GroundTruthPoses",
    "GroundTruthObjects",
    "Tracks",
    "FrameAlignment",
)

SCENARIO_TOPIC = "/scenario"
GT_POSES_TOPIC = "/groundtruth/poses"
GT_OBJECTS_TOPIC = "/groundtruth/objects"

_SYMMETRY_TOL = 1e-6
_PSD_TOL = 1e-6


MAX_DETECTIONS = 10_000
"""Detections in one ``/<robot>/detections`` message at most (a documented limit: every frame's cost is near
linear in them, and a robot's exchange carries at most ``transport.wire.MAX_IDS`` = 10,000 track ids)."""


class LogFormatError(ValueError):
    """A message that breaks the log spec. Names where: topic, stamp and field.

    Fields that are not JSON paths are written in angle brackets: ``<topic>`` (the topic name),
    ``<schema>`` and ``<message_encoding>`` (the MCAP channel), ``<log_time>`` / ``<publish_time>`` (the MCAP
    record), ``<json>`` (the payload does not parse), ``<message>`` (the message as a whole).
    """

    def __init__(self, topic: str, stamp: float | None, field: str | None, reason: str):
        self.topic = topic
        self.stamp = stamp
        self.field = field
        self.reason = reason
        where = f"{topic}" + (f" at stamp {stamp:.9f}" if stamp is not None else "")
        what = f", field '{field}'" if field else ""
        super().__init__(f"{where}{what}: {reason}")

    def __reduce__(self):
        # Picklable (e.g. across worker processes) despite the four-argument constructor.
        return (type(self), (self.topic, self.stamp, self.field, self.reason))


@dataclass(frozen=True)
class TopicKind:
    """What a topic carries: the schema name, and the robot (and neighbour) it belongs to."""

    schema: str
    robot: str | None = None
    neighbor: str | None = None


_ROBOT_TOPIC = re.compile(r"^/(?P<robot>[^/]+)/(?P<kind>odometry|detections|tracks)$")
_ALIGNMENT_TOPIC = re.compile(r"^/(?P<robot>[^/]+)/alignment/(?P<neighbor>[^/]+)$")
_ROBOT_KINDS = {"odometry": "Odometry", "detections": "Detections", "tracks": "Tracks"}


def classify_topic(topic: str) -> TopicKind | None:
    """Map a topic name to its schema, or None for a topic the spec does not define."""
    if topic == SCENARIO_TOPIC:
        return TopicKind("Scenario")
    if topic == GT_POSES_TOPIC:
        return TopicKind("GroundTruthPoses")
    if topic == GT_OBJECTS_TOPIC:
        return TopicKind("GroundTruthObjects")
    if topic.startswith("/groundtruth/"):
        return None
    match = _ROBOT_TOPIC.match(topic)
    if match:
        return TopicKind(_ROBOT_KINDS[match["kind"]], robot=match["robot"])
    match = _ALIGNMENT_TOPIC.match(topic)
    if match:
        return TopicKind("FrameAlignment", robot=match["robot"], neighbor=match["neighbor"])
    return None


def topic_for(message) -> str:
    """The spec topic of a typed message."""
    if isinstance(message, Scenario):
        return SCENARIO_TOPIC
    if isinstance(message, Odometry):
        return f"/{message.robot}/odometry"
    if isinstance(message, Detections):
        return f"/{message.robot}/detections"
    if isinstance(message, Tracks):
        return f"/{message.robot}/tracks"
    if isinstance(message, FrameAlignment):
        return f"/{message.robot}/alignment/{message.neighbor}"
    if isinstance(message, GroundTruthPoses):
        return GT_POSES_TOPIC
    if isinstance(message, GroundTruthObjects):
        return GT_OBJECTS_TOPIC
    raise TypeError(f"not a log message: {type(message).__name__}")


@cache
def load_schema(name: str) -> dict:
    """The shipped JSON Schema ``motlee_graph.<name>``."""
    if name not in SCHEMA_NAMES:
        raise KeyError(f"unknown schema {name!r}; known: {', '.join(SCHEMA_NAMES)}")
    text = resources.files("motlee_graph").joinpath("schemas", f"{name}.json").read_text()
    return json.loads(text)


@cache
def _validator(name: str) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(load_schema(name))


@cache
def _fast_check(name: str):
    return compile_schema(load_schema(name))


def _schema_error(name: str, data: Any) -> jsonschema.ValidationError | None:
    """The best schema error of ``data``, or None when it conforms (fast check first, jsonschema decides)."""
    fast = _fast_check(name)
    if fast is not None and fast(data):
        return None
    validator = _validator(name)
    return jsonschema.exceptions.best_match(validator.iter_errors(data))


# ---------------------------------------------------------------------------------------------- encoding


def _pose(p: Pose) -> dict:
    return {"x": float(p.x), "y": float(p.y), "theta": float(p.theta)}


def _flat(matrix: np.ndarray) -> list[float]:
    return np.asarray(matrix, dtype=float).ravel().tolist()  # Python floats of the same values


def encode(message) -> dict:
    """The spec's JSON dictionary for a typed message."""
    if isinstance(message, Scenario):
        return {
            "version": message.version,
            "name": message.name,
            "robots": list(message.robots),
            "rate_hz": float(message.rate_hz),
            "links": None if message.links is None else [list(link) for link in message.links],
            "object_class": message.object_class,
            "landmark_class": message.landmark_class,
            "initial_alignment": None
            if message.initial_alignment is None
            else {robot: _pose(pose) for robot, pose in message.initial_alignment.items()},
        }
    if isinstance(message, Odometry):
        return {"stamp": float(message.stamp), "pose": _pose(message.pose), "covariance": _flat(message.covariance)}
    if isinstance(message, Detections):
        return {
            "stamp": float(message.stamp),
            "detections": [
                {"class": d.class_name, "position": _flat(d.position), "covariance": _flat(d.covariance)}
                for d in message.detections
            ],
        }
    if isinstance(message, GroundTruthPoses):
        return {"stamp": float(message.stamp), "poses": {r: _pose(p) for r, p in message.poses.items()}}
    if isinstance(message, GroundTruthObjects):
        return {
            "stamp": float(message.stamp),
            "objects": [
                {"id": o.id, "class": o.class_name, "position": _flat(o.position), "observed_by": list(o.observed_by)}
                for o in message.objects
            ],
        }
    if isinstance(message, Tracks):
        return {
            "stamp": float(message.stamp),
            "tracks": [
                {
                    "id": t.id,
                    "position": _flat(t.position),
                    "velocity": _flat(t.velocity),
                    "covariance": _flat(t.covariance),
                }
                for t in message.tracks
            ],
        }
    if isinstance(message, FrameAlignment):
        return {
            "stamp": float(message.stamp),
            "neighbor": message.neighbor,
            "transform": _pose(message.transform),
            "covariance": _flat(message.covariance),
        }
    raise TypeError(f"not a log message: {type(message).__name__}")


def _finite(values) -> bool:
    """Whether floats are all finite: their sum is NaN or infinite if one is (an overflow only says "not sure")."""
    return math.isfinite(sum(values))


def plainly_valid(topic: str, message, payload: dict, scenario: Scenario) -> bool:
    """Whether ``payload = encode(message)`` is plainly a message that :func:`decode` accepts on ``topic``.

    For the writer's own typed Odometry, Detections, Tracks and FrameAlignment: their shapes and types are
    fixed by :mod:`.messages` and :func:`encode`, so what is left of the reader's checks is run on them
    directly (the topic's robots, finite numbers, string ids, symmetric PSD covariances), without walking the
    JSON schema. False means "not sure" (another type, or a possible breach): :func:`decode` then decides and
    names the breach, so that nothing it would reject is written.
    """
    kind = classify_topic(topic)
    kind_type = type(message)
    if kind is None or kind.schema != kind_type.__name__ or kind.robot not in scenario.robots:
        return False
    if not _finite((payload["stamp"],)):
        return False
    if kind_type is Odometry:
        return (
            _finite(payload["pose"].values())
            and _finite(payload["covariance"])
            and _plainly_psd(payload["covariance"], 3)
        )
    if kind_type is FrameAlignment:
        neighbor = payload["neighbor"]
        return (
            isinstance(neighbor, str)
            and neighbor == kind.neighbor != kind.robot
            and neighbor in scenario.robots
            and _finite(payload["transform"].values())
            and _finite(payload["covariance"])
            and _plainly_psd(payload["covariance"], 3)
        )
    if kind_type is Detections:
        return all(
            isinstance(d["class"], str)
            and _finite(d["position"])
            and _finite(d["covariance"])
            and _plainly_psd(d["covariance"], 2)
            for d in payload["detections"]
        )
    if kind_type is Tracks:
        return all(
            isinstance(t["id"], str)
            and _finite(t["position"])
            and _finite(t["velocity"])
            and _finite(t["covariance"])
            and _plainly_psd(t["covariance"], 4)
            for t in payload["tracks"]
        )
    return False


# ---------------------------------------------------------------------------------------------- decoding


_LONG_DIGITS = re.compile(rb"[0-9]{19}")


def parse_json(data: bytes) -> Any:
    """The JSON value of a message payload, exactly as ``json.loads`` parses it, but faster (orjson).

    orjson is used only where it gives the same value: it refuses ``NaN``/``Infinity``, numbers beyond the
    float range, lone surrogates and anything but UTF-8 (``json.loads`` then parses them as it always did,
    so that validation rejects them with the same errors), and it reads integers beyond 64 bits as floats,
    so a payload with a run of 19 digits goes to ``json.loads`` too.

    Raises:
        json.JSONDecodeError, UnicodeDecodeError: as ``json.loads`` does.
    """
    if _LONG_DIGITS.search(data) is None:
        try:
            return orjson.loads(data)
        except orjson.JSONDecodeError:
            pass
    return json.loads(data)


_FLOAT_MAX = sys.float_info.max


def _all_finite(value: Any) -> bool:
    """Whether every number inside a JSON value is finite and within :data:`MAX_MAGNITUDE`: the fast path
    of :func:`_first_non_finite`."""
    stack = [value]
    while stack:
        item = stack.pop()
        kind = type(item)
        if kind is float:
            if not -MAX_MAGNITUDE <= item <= MAX_MAGNITUDE:  # also NaN, which compares false
                return False
        elif kind is list:
            stack.extend(item)
        elif kind is dict:
            stack.extend(item.values())
        elif kind is int:
            if abs(item) > MAX_MAGNITUDE:
                return False
        elif kind is not str and kind is not bool and item is not None:
            return _first_non_finite(item) is None  # subclasses, other mappings: the careful way
    return True


def _first_non_finite(value: Any, path: str = "") -> str | None:
    """JSON path of the first NaN, infinity or number beyond :data:`MAX_MAGNITUDE` inside ``value``, or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) and abs(value) <= MAX_MAGNITUDE else (path or "<message>")
    if isinstance(value, int) and not isinstance(value, bool):
        # JSON integers are unbounded; compared as integers, so one beyond float range does not overflow.
        return None if abs(value) <= MAX_MAGNITUDE else (path or "<message>")
    if isinstance(value, Mapping):
        for key, item in value.items():
            found = _first_non_finite(item, f"{path}.{key}" if path else str(key))
            if found is not None:
                return found
    elif isinstance(value, list):
        for index, item in enumerate(value):
            found = _first_non_finite(item, f"{path}[{index}]")
            if found is not None:
                return found
    return None


def _json_path(parts) -> str:
    path = ""
    for part in parts:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return path


def _schema_error_path(error: jsonschema.ValidationError) -> str:
    """The JSON path of a schema violation; for a missing property, the path of that property."""
    parts = list(error.absolute_path)
    if error.validator == "required" and isinstance(error.instance, Mapping):
        missing = [name for name in error.validator_value if name not in error.instance]
        if missing:
            parts.append(missing[0])
    return _json_path(parts) or "<message>"


def _stamp_of(data: Any) -> float | None:
    if isinstance(data, Mapping):
        stamp = data.get("stamp")
        if isinstance(stamp, int | float) and not isinstance(stamp, bool) and _first_non_finite(stamp) is None:
            return float(stamp)
    return None


def _covariance_flaws(matrices: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per matrix of a (k, n, n) stack: max |C - C^T|, the smallest eigenvalue of the symmetric part, and
    whether each is beyond its tolerance (relative to the matrix's largest entry)."""
    scale = np.maximum(np.max(np.abs(matrices), axis=(1, 2)), 1e-12)
    asymmetry = np.max(np.abs(matrices - matrices.transpose(0, 2, 1)), axis=(1, 2))
    smallest = np.linalg.eigvalsh(0.5 * (matrices + matrices.transpose(0, 2, 1)))[:, 0]
    asymmetric = (asymmetry > _SYMMETRY_TOL * scale) & (asymmetry > 1e-12)
    indefinite = (smallest < -_PSD_TOL * scale) & (smallest < -1e-12)
    return asymmetry, smallest, asymmetric, indefinite


def _check_covariances(topic: str, stamp: float | None, fields: list[str], flats: list, n: int) -> np.ndarray:
    """Check a batch of flat n x n covariances for symmetry and positive semi-definiteness, relative to
    each matrix's largest entry; returns them as a (k, n, n) array. Raises for the first bad one."""
    matrices = np.asarray(flats, dtype=float).reshape(len(flats), n, n)
    if not len(flats):
        return matrices
    asymmetry, smallest, asymmetric, indefinite = _covariance_flaws(matrices)
    for index in np.flatnonzero(asymmetric | indefinite)[:1]:
        if asymmetric[index]:
            reason = f"covariance is not symmetric (max |C - C^T| = {asymmetry[index]:.3g})"
        else:
            reason = f"covariance is not positive semi-definite (smallest eigenvalue {smallest[index]:.3g})"
        raise LogFormatError(topic, stamp, fields[index], reason)
    return matrices


def _smallest_eigenvalue(flat: list, n: int) -> float:
    """The smallest eigenvalue of the symmetric part of a flat 2x2 or 3x3 matrix, in closed form.

    2x2: ``(a + d) / 2 - hypot((a - d) / 2, b)``. 3x3: the trigonometric solution of the characteristic
    cubic (O. K. Smith, 1961): with ``q = tr(A) / 3``, ``p = sqrt(tr((A - qI)^2) / 6)`` and
    ``r = det((A - qI) / p) / 2``, the eigenvalues are ``q + 2p cos(acos(r) / 3 + 2 pi k / 3)``. ``acos`` near +-1
    loses half the digits, so its error is up to about 4e-8 of the largest entry (2e-8 in the tests), while
    the squares of the entries do not overflow.
    """
    if n == 2:
        a, b, c, d = flat
        return 0.5 * (a + d) - math.hypot(0.5 * (a - d), 0.5 * (b + c))
    a, b, c, d, e, f, g, h, i = flat
    ab, ac, bc = 0.5 * (b + d), 0.5 * (c + g), 0.5 * (f + h)  # the symmetric part's off-diagonal
    q = (a + e + i) / 3.0
    off = ab * ab + ac * ac + bc * bc
    p = math.sqrt(((a - q) ** 2 + (e - q) ** 2 + (i - q) ** 2 + 2.0 * off) / 6.0)
    if p == 0.0:
        return q  # a multiple of I
    x, y, z = (a - q) / p, (e - q) / p, (i - q) / p
    u, v, w = ab / p, ac / p, bc / p
    r = 0.5 * (x * (y * z - w * w) - u * (u * z - w * v) + v * (u * w - y * v))
    phi = math.acos(min(1.0, max(-1.0, r))) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


def _plainly_psd(flat: list, n: int) -> bool:
    """A fast sufficient test that a flat n x n covariance of plain floats passes :func:`_check_covariances`.

    Symmetric within its tolerance, and then for 2x2 and 3x3 a closed-form smallest eigenvalue above half the
    PSD tolerance (a margin of more than ten times the closed form's worst error); for larger ones a
    Cholesky factorisation of the symmetric part that succeeds, which bounds the smallest eigenvalue below by
    about ``-n^2 eps`` of the largest entry (its backward error), far inside the tolerance. False means "not
    sure" (also for a singular n x n with n > 3): then :func:`_check_covariances` decides.
    """
    scale = max(max(map(abs, flat)), 1e-12)
    if scale > 1e150:
        return False  # squares would overflow
    asymmetry = max([abs(flat[r * n + c] - flat[c * n + r]) for r in range(n) for c in range(r)], default=0.0)
    if asymmetry > _SYMMETRY_TOL * scale and asymmetry > 1e-12:
        return False
    if n <= 3:
        return _smallest_eigenvalue(flat, n) >= -0.5 * _PSD_TOL * scale  # False for NaN too
    lower: list[list[float]] = []  # Cholesky rows of the symmetric part
    for r in range(n):
        row = []
        for c in range(r + 1):
            other = lower[c] if c < r else row
            value = 0.5 * (flat[r * n + c] + flat[c * n + r]) - sum(row[k] * other[k] for k in range(c))
            if c < r:
                row.append(value / lower[c][c])
            elif value > 0.0:
                row.append(math.sqrt(value))
            else:
                return False
        lower.append(row)
    return True


def _check_small_covariances(topic: str, stamp: float | None, fields: list[str], flats: list, n: int) -> None:
    """:func:`_check_covariances` for flat 2x2 or 3x3 covariances of plain floats, without numpy for the many
    that are plainly PSD (one ``eigvalsh`` per message costs more than the closed form for all its rows)."""
    for flat in flats:
        if not _plainly_psd(flat, n):
            _check_covariances(topic, stamp, fields, flats, n)
            return


def _pose_from(data: Mapping) -> Pose:
    return Pose(float(data["x"]), float(data["y"]), float(data["theta"]))


def decode(
    topic: str,
    data: Any,
    scenario: Scenario | None = None,
    *,
    schema: str | None = None,
    log_time: int | None = None,
):
    """Validate one decoded JSON message and build its typed form.

    Args:
        topic: the MCAP channel topic.
        data: the decoded JSON value.
        scenario: the log's scenario, used to check robot names; None only when decoding ``/scenario``.
        schema: the channel's schema name (``motlee_graph.X``) when known; must match the topic.
        log_time: the MCAP record's log time [ns]; names the stamp in errors when the message has no
            usable ``stamp`` of its own (``/scenario``, or a missing or malformed stamp).

    Raises:
        LogFormatError: naming topic, stamp and field, for any breach of the spec.
    """
    # One function on purpose: the envelope checks run first and in one order (topic, schema, object,
    # non-finite numbers, version, JSON Schema), so the error names the first breach; then one short branch
    # per schema builds the typed message, all sharing the stamp and the robot-name check.
    kind = classify_topic(topic)
    stamp = _stamp_of(data)
    where = stamp if stamp is not None else (None if log_time is None else log_time * 1e-9)
    if kind is None:
        raise LogFormatError(topic, where, "<topic>", "topic is not defined by the log spec")
    if schema is not None and schema != f"motlee_graph.{kind.schema}":
        raise LogFormatError(
            topic, where, "<schema>", f"schema {schema!r} does not match topic (expected motlee_graph.{kind.schema})"
        )
    if not isinstance(data, Mapping):
        raise LogFormatError(topic, where, "<message>", f"message is a JSON {type(data).__name__}, not an object")
    bad = None if _all_finite(data) else _first_non_finite(data)
    if bad is not None:
        raise LogFormatError(
            topic, where, bad, f"non-finite number (NaN or infinity) or one beyond +-{MAX_MAGNITUDE:g}"
        )
    if kind.schema == "Scenario":
        version = data.get("version")
        if isinstance(version, bool) or version != LOG_FORMAT_VERSION:
            raise LogFormatError(
                topic, where, "version", f"unknown log format version {version!r} (this reader knows 1)"
            )
    error = _schema_error(kind.schema, data)
    if error is not None:
        raise LogFormatError(topic, where, _schema_error_path(error), error.message)
    if kind.schema == "Scenario":
        return _decode_scenario(topic, data, where)
    if scenario is None:
        raise LogFormatError(topic, stamp, "<message>", "message before /scenario")
    robots = set(scenario.robots)

    def require_robot(name: str, field: str) -> None:
        if name not in robots:
            raise LogFormatError(
                topic, stamp, field, f"robot {name!r} is not in the scenario's robots {sorted(robots)}"
            )

    if kind.robot is not None:
        require_robot(kind.robot, "<topic>")
    if kind.neighbor is not None:
        require_robot(kind.neighbor, "<topic>")
        if kind.neighbor == kind.robot:
            raise LogFormatError(topic, stamp, "<topic>", "a robot has no frame alignment to itself")
    if kind.schema == "Odometry":
        _check_small_covariances(topic, stamp, ["covariance"], [data["covariance"]], 3)
        return Odometry(kind.robot, stamp, _pose_from(data["pose"]), data["covariance"])
    if kind.schema == "Detections":
        items = data["detections"]
        if len(items) > MAX_DETECTIONS:
            raise LogFormatError(
                topic, stamp, "detections", f"{len(items)} detections in one message; at most {MAX_DETECTIONS}"
            )
        covs = [item["covariance"] for item in items]
        fields = [f"detections[{index}].covariance" for index in range(len(items))]
        _check_small_covariances(topic, stamp, fields, covs, 2)
        detections = (Detection(i["class"], i["position"], c) for i, c in zip(items, covs, strict=True))
        return Detections(kind.robot, stamp, tuple(detections))
    if kind.schema == "GroundTruthPoses":
        for robot in data["poses"]:
            require_robot(robot, f"poses.{robot}")
        return GroundTruthPoses(stamp, {r: _pose_from(p) for r, p in data["poses"].items()})
    if kind.schema == "GroundTruthObjects":
        objects = []
        for index, item in enumerate(data["objects"]):
            for position, robot in enumerate(item["observed_by"]):
                require_robot(robot, f"objects[{index}].observed_by[{position}]")
            objects.append(GroundTruthObject(item["id"], item["class"], item["position"], tuple(item["observed_by"])))
        return GroundTruthObjects(stamp, tuple(objects))
    if kind.schema == "Tracks":
        items = data["tracks"]
        fields = [f"tracks[{index}].covariance" for index in range(len(items))]
        covs = _check_covariances(topic, stamp, fields, [item["covariance"] for item in items], 4)
        tracks = (Track(i["id"], i["position"], i["velocity"], c) for i, c in zip(items, covs, strict=True))
        return Tracks(kind.robot, stamp, tuple(tracks))
    if kind.schema == "FrameAlignment":
        if data["neighbor"] != kind.neighbor:
            raise LogFormatError(topic, stamp, "neighbor", f"neighbor {data['neighbor']!r} does not match the topic")
        _check_small_covariances(topic, stamp, ["covariance"], [data["covariance"]], 3)
        return FrameAlignment(kind.robot, kind.neighbor, stamp, _pose_from(data["transform"]), data["covariance"])
    raise AssertionError(kind)


def _decode_scenario(topic: str, data: Mapping, stamp: float | None) -> Scenario:
    robots = tuple(data["robots"])
    for index, robot in enumerate(robots):
        if "/" in robot:
            raise LogFormatError(topic, stamp, f"robots[{index}]", f"robot name {robot!r} contains '/'")
    known = set(robots)
    links = data.get("links")
    if links is not None:
        for index, link in enumerate(links):
            for side, robot in enumerate(link):
                if robot not in known:
                    raise LogFormatError(topic, stamp, f"links[{index}][{side}]", f"robot {robot!r} is not in robots")
            if link[0] == link[1]:
                raise LogFormatError(topic, stamp, f"links[{index}]", "a link must join two different robots")
    initial = data.get("initial_alignment")
    if initial is not None:
        for robot in initial:
            if robot not in known:
                raise LogFormatError(topic, stamp, f"initial_alignment.{robot}", f"robot {robot!r} is not in robots")
        initial = {robot: _pose_from(pose) for robot, pose in initial.items()}
    return Scenario(
        name=data["name"],
        robots=robots,
        rate_hz=float(data["rate_hz"]),
        object_class=data["object_class"],
        links=None if links is None else tuple((a, b) for a, b in links),
        landmark_class=data.get("landmark_class"),
        initial_alignment=initial,
        version=int(data["version"]),
    )
