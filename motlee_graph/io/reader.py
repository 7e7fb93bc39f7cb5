"""Reading spec logs with the validation the spec requires.

Strict mode (the default) raises :class:`LogFormatError` at the first bad message. Lenient mode skips a bad
message, logs a warning naming topic, stamp and field, and keeps it in ``rejections`` so that nothing is
lost silently. Topics the spec does not define are not errors: they are counted in ``ignored_topics`` and
logged once each.
"""

from __future__ import annotations

import json
import logging
import os
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from zstandard import ZstdError

from .codec import (
    GT_OBJECTS_TOPIC,
    GT_POSES_TOPIC,
    SCENARIO_TOPIC,
    LogFormatError,
    classify_topic,
    decode,
    parse_json,
    topic_for,
)
from .messages import (
    Detections,
    FrameAlignment,
    GroundTruthObjects,
    GroundTruthPoses,
    Odometry,
    Scenario,
    Tracks,
)

__all__ = ["STAMP_TOLERANCE", "Frame", "JsonDecoderFactory", "Log", "LogReader", "read_log"]

logger = logging.getLogger(__name__)

STAMP_TOLERANCE = 1e-3
"""Readers match stamps within 1 ms (the spec): Unix-second stamps are not exact to the nanosecond."""

GROUNDTRUTH_TOPICS = (GT_POSES_TOPIC, GT_OBJECTS_TOPIC)


class JsonDecoderFactory(DecoderFactory):
    """mcap ships no JSON decoder; this one decodes ``json`` messages (NaN and Infinity are parsed, so that
    validation can reject them with a clear error instead of a parse failure)."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json":
            return None
        return parse_json


RUN_METADATA = "motlee_graph.run"
"""Name of the MCAP metadata record in which an output says what wrote it (``method``, ``motlee_graph``)."""


CONTAINER_ERRORS = (
    McapError,
    ZstdError,  # a corrupt zstd chunk
    RuntimeError,  # a corrupt lz4 chunk
    struct.error,
    EOFError,
    ValueError,
    IndexError,
    KeyError,
    OverflowError,
    OSError,  # e.g. a seek before the start of a file too short to have a footer
    MemoryError,  # a damaged size field that asks a decompressor for more than there is memory
)
"""What the mcap library raises on a damaged file (its own errors, the decompressors' and those of parsing
bytes): the reader turns each into one :class:`LogFormatError` naming the file."""


class _ClampedReads:
    """A binary file whose ``read(n)`` never asks for more than is left in it. A damaged length field of an
    MCAP record would otherwise have the read allocate the whole length (gigabytes) before finding the file
    short; clamped, the read comes back short, as it would anyway, and mcap reports the end of the file."""

    def __init__(self, stream):
        self._stream = stream
        self._size = os.fstat(stream.fileno()).st_size

    def read(self, size: int = -1) -> bytes:
        if size is not None and size >= 0:
            size = min(size, max(0, self._size - self._stream.tell()))
        return self._stream.read(size)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


@contextmanager
def _open_mcap(path: Path):
    with path.open("rb") as stream:
        yield _ClampedReads(stream)


def _describe(error: BaseException) -> str:
    """One line for an exception of the mcap library (some carry none, e.g. ``EndOfFile()``)."""
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def read_run_metadata(path: str | Path) -> dict[str, str]:
    """The :data:`RUN_METADATA` record of an MCAP file (``{}`` when it has none, e.g. an input log).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a readable MCAP file (the message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    try:
        with _open_mcap(path) as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == RUN_METADATA:
                    return dict(record.metadata)
    except CONTAINER_ERRORS as error:
        raise ValueError(f"{path}: not a readable MCAP file ({_describe(error)})") from None
    return {}


def _ns_to_s(ns: int) -> float:
    return ns * 1e-9


_TOLERANCE_NS = round(STAMP_TOLERANCE * 1e9)


class LogReader:
    """Iterate the typed, validated messages of a spec log, in the file's order (which the spec requires
    to be time order; a stamp that goes backwards on a topic is an error, not something to sort away).

    Checks, beyond those of :func:`~motlee_graph.io.codec.decode`: ``/scenario`` exists, is the first
    message and is stamped (``log_time``) with the first frame's stamp; there is only one; every channel has
    message encoding ``json`` and a ``jsonschema`` schema named for its topic; payloads parse as JSON;
    ``log_time`` and ``publish_time`` match the message's stamp within :data:`STAMP_TOLERANCE`; stamps do
    not go backwards on a topic, nor fall more than :data:`STAMP_TOLERANCE` behind the newest stamp read.

    Args:
        path: the MCAP file.
        lenient: skip bad messages (with a warning and a record in ``rejections``) instead of raising. A
            ``/scenario`` that is missing or does not decode is always an error, since nothing can be read
            without it; a misplaced one is a rejection.
        groundtruth: when False, the ground-truth topics are never read or decoded. Methods other than
            ``groundtruth`` read logs this way, so they cannot see ground truth even by accident.
        topics: when given, read only these topics (``/scenario`` is always read).

    ``ignored_topics`` counts the messages on topics the spec does not define (each such topic is logged
    once); both it and ``rejections`` are complete once the messages have been iterated.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        lenient: bool = False,
        groundtruth: bool = True,
        topics: Iterable[str] | None = None,
    ):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"log file not found: {self.path}")
        if self.path.is_dir():
            raise LogFormatError(str(self.path), None, None, "is a directory, not a log file (LOG.mcap)")
        self.lenient = lenient
        self.groundtruth = groundtruth
        self.only_topics = None if topics is None else set(topics)
        self.rejections: list[LogFormatError] = []
        self.ignored_topics: Counter[str] = Counter()
        self.scenario_log_time: int | None = None
        self.scenario = self._read_scenario()

    # ------------------------------------------------------------------------------------------ plumbing

    def _records(self, topics: Iterable[str] | None = None) -> Iterator:
        """(schema, channel, message) records in file order; MCAP-level damage (a bad chunk, CRC or index)
        is a LogFormatError naming the file and the last good message before it, in lenient mode too: a
        chunk holds many messages, and which ones it held cannot be told once it does not decode."""
        last = None  # the stamp of the last good record, to say where the damage is
        with _open_mcap(self.path) as stream:
            try:
                reader = make_reader(stream, validate_crcs=True)
                summary = reader.get_summary()
                # The index can only narrow the read when it lists the channels.
                wanted = None if topics is None or summary is None or not summary.channels else list(topics)
                for record in reader.iter_messages(topics=wanted, log_time_order=False):
                    last = record[2].log_time
                    if topics is None or record[1].topic in topics:
                        yield record
            except CONTAINER_ERRORS as error:
                where = "" if last is None else f" after the message at {_ns_to_s(last):.9f} s"
                raise LogFormatError(
                    str(self.path), None, None, f"not a readable MCAP file{where} ({_describe(error)})"
                ) from None

    def _reject(self, error: LogFormatError) -> None:
        if not self.lenient:
            raise error
        logger.warning("skipping bad message: %s", error)
        self.rejections.append(error)

    def _payload(self, schema, channel, message, schema_name: str):
        """The JSON value of one record, after the channel checks; raises LogFormatError."""
        topic = channel.topic
        stamp = _ns_to_s(message.log_time)
        if channel.message_encoding != "json":
            raise LogFormatError(
                topic, stamp, "<message_encoding>", f"message encoding {channel.message_encoding!r}, expected 'json'"
            )
        if schema is None:
            raise LogFormatError(topic, stamp, "<schema>", f"channel has no schema (expected {schema_name})")
        if schema.encoding != "jsonschema":
            raise LogFormatError(
                topic, stamp, "<schema>", f"schema encoding {schema.encoding!r}, expected 'jsonschema'"
            )
        try:
            return parse_json(message.data)
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise LogFormatError(topic, stamp, "<json>", f"invalid JSON ({error})") from None
        except RecursionError:
            raise LogFormatError(topic, stamp, "<json>", "JSON nested too deeply to read") from None

    # ------------------------------------------------------------------------------------------ /scenario

    def _read_scenario(self) -> Scenario:
        first = None  # the first record on a topic the spec defines (other topics may come anywhere)
        found = None  # the first /scenario record
        after = None  # the first record on a spec topic after it
        for record in self._records():
            topic = record[1].topic
            if first is None and classify_topic(topic) is not None:
                first = record
            if topic == SCENARIO_TOPIC:
                if found is None:
                    found = record
                continue
            if found is not None and classify_topic(topic) is not None:
                after = record
                break
        if found is None:
            stamp = None if first is None else _ns_to_s(first[2].log_time)
            raise LogFormatError(SCENARIO_TOPIC, stamp, "<message>", f"{self.path}: the log has no /scenario message")
        schema, channel, message = found
        data = self._payload(schema, channel, message, "motlee_graph.Scenario")
        scenario = decode(SCENARIO_TOPIC, data, schema=schema.name, log_time=message.log_time)
        self.scenario_log_time = message.log_time
        stamp = _ns_to_s(message.log_time)
        if first is not found:
            self._reject(
                LogFormatError(
                    SCENARIO_TOPIC, stamp, "<message>", f"/scenario is not the first message (after {first[1].topic})"
                )
            )
        elif after is not None and abs(message.log_time - after[2].log_time) > _TOLERANCE_NS:
            self._reject(
                LogFormatError(
                    SCENARIO_TOPIC,
                    stamp,
                    "<log_time>",
                    f"log_time must be the first frame's stamp ({_ns_to_s(after[2].log_time):.9f})",
                )
            )
        return scenario

    # ------------------------------------------------------------------------------------------ messages

    def _wanted(self, topic: str) -> bool:
        if topic == SCENARIO_TOPIC:
            return True  # to find a second one
        if not self.groundtruth and topic.startswith("/groundtruth/"):
            return False
        return self.only_topics is None or topic in self.only_topics

    def _topics(self) -> set[str] | None:
        """The topics to read, from the file's index; None when the file has no index of its channels."""
        with _open_mcap(self.path) as stream:
            try:
                summary = make_reader(stream).get_summary()
            except CONTAINER_ERRORS as error:
                raise LogFormatError(
                    str(self.path), None, None, f"not a readable MCAP file ({_describe(error)})"
                ) from None
        if summary is None or not summary.channels:
            return None
        return {channel.topic for channel in summary.channels.values() if self._wanted(channel.topic)}

    def __iter__(self) -> Iterator:
        last_stamp: dict[str, float] = {}
        newest: float | None = None
        scenarios = 0
        topics = self._topics()
        for schema, channel, message in self._records(topics):
            topic = channel.topic
            if topics is None and not self._wanted(topic):
                continue
            if topic == SCENARIO_TOPIC:
                scenarios += 1
                if scenarios > 1:
                    self._reject(
                        LogFormatError(topic, _ns_to_s(message.log_time), "<message>", "a second /scenario message")
                    )
                continue
            kind = classify_topic(topic)
            if kind is None:
                if topic not in self.ignored_topics:
                    logger.warning("%s: ignoring topic %s, which the log spec does not define", self.path, topic)
                self.ignored_topics[topic] += 1
                continue
            try:
                data = self._payload(schema, channel, message, f"motlee_graph.{kind.schema}")
                typed = decode(topic, data, self.scenario, schema=schema.name, log_time=message.log_time)
                for name, ns in (("<log_time>", message.log_time), ("<publish_time>", message.publish_time)):
                    if abs(ns - typed.stamp * 1e9) > _TOLERANCE_NS:
                        raise LogFormatError(
                            topic,
                            typed.stamp,
                            name,
                            f"{name[1:-1]} {ns} ns does not match the stamp (round(stamp*1e9))",
                        )
            except LogFormatError as error:
                self._reject(error)
                continue
            previous = last_stamp.get(topic)
            if previous is not None and typed.stamp < previous:
                self._reject(
                    LogFormatError(topic, typed.stamp, "stamp", f"stamp goes backwards (previous {previous:.9f})")
                )
                continue
            if newest is not None and typed.stamp < newest - STAMP_TOLERANCE:
                # Each topic is in order, but the log is not: a message older than the current frame.
                self._reject(
                    LogFormatError(topic, typed.stamp, "stamp", f"message is older than the frame at {newest:.9f}")
                )
                continue
            last_stamp[topic] = typed.stamp
            newest = typed.stamp if newest is None else max(newest, typed.stamp)
            yield typed


@dataclass
class Frame:
    """Everything stamped at one frame (stamps equal within :data:`STAMP_TOLERANCE`)."""

    stamp: float
    odometry: dict[str, Odometry] = field(default_factory=dict)
    detections: dict[str, Detections] = field(default_factory=dict)
    groundtruth_poses: GroundTruthPoses | None = None
    groundtruth_objects: GroundTruthObjects | None = None
    tracks: dict[str, Tracks] = field(default_factory=dict)
    alignments: list[FrameAlignment] = field(default_factory=list)


@dataclass
class Log:
    """A whole log in memory, grouped into frames."""

    path: Path
    scenario: Scenario
    frames: list[Frame]
    rejections: list[LogFormatError] = field(default_factory=list)
    ignored_topics: Counter = field(default_factory=Counter)

    @property
    def has_groundtruth(self) -> bool:
        return any(f.groundtruth_poses is not None for f in self.frames)

    @property
    def duration(self) -> float:
        return self.frames[-1].stamp - self.frames[0].stamp if self.frames else 0.0

    def alignments(self) -> list[FrameAlignment]:
        return [a for frame in self.frames for a in frame.alignments]


def _place(frame: Frame, message, lenient_reject) -> None:
    def once(slot: dict, key: str, topic: str):
        if key in slot:
            lenient_reject(LogFormatError(topic, message.stamp, "<message>", "two messages on this topic in one frame"))
            return False
        return True

    if isinstance(message, Odometry):
        if once(frame.odometry, message.robot, f"/{message.robot}/odometry"):
            frame.odometry[message.robot] = message
    elif isinstance(message, Detections):
        if once(frame.detections, message.robot, f"/{message.robot}/detections"):
            frame.detections[message.robot] = message
    elif isinstance(message, Tracks):
        if once(frame.tracks, message.robot, f"/{message.robot}/tracks"):
            frame.tracks[message.robot] = message
    elif isinstance(message, FrameAlignment):
        frame.alignments.append(message)
    elif isinstance(message, GroundTruthPoses):
        if frame.groundtruth_poses is not None:
            lenient_reject(LogFormatError(GT_POSES_TOPIC, message.stamp, "<message>", "two messages in one frame"))
        else:
            frame.groundtruth_poses = message
    elif isinstance(message, GroundTruthObjects):
        if frame.groundtruth_objects is not None:
            lenient_reject(LogFormatError(GT_OBJECTS_TOPIC, message.stamp, "<message>", "two messages in one frame"))
        else:
            frame.groundtruth_objects = message


def read_log(
    path: str | Path,
    *,
    lenient: bool = False,
    groundtruth: bool = True,
    topics: Iterable[str] | None = None,
) -> Log:
    """Read and validate a whole log, grouped into frames by stamp (within 1 ms).

    See :class:`LogReader` for the arguments.
    """
    reader = LogReader(path, lenient=lenient, groundtruth=groundtruth, topics=topics)
    frames: list[Frame] = []
    for message in reader:
        if not frames or message.stamp > frames[-1].stamp + STAMP_TOLERANCE:
            frames.append(Frame(stamp=message.stamp))
        elif message.stamp < frames[-1].stamp - STAMP_TOLERANCE:
            # LogReader already rejects these; kept so that a frame can never hold an older message.
            reader._reject(
                LogFormatError(
                    topic_for(message),
                    message.stamp,
                    "stamp",
                    f"message is older than the frame at {frames[-1].stamp:.9f}",
                )
            )
            continue
        _place(frames[-1], message, reader._reject)
    return Log(reader.path, reader.scenario, frames, reader.rejections, reader.ignored_topics)
