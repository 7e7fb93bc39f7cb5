"""Reading and writing ROS 2 bags in MCAP storage (rosbag2's default), without a ROS installation.

Writing uses ``mcap-ros2-support`` with the definitions of :mod:`.msgdefs` (CDR messages, ``ros2msg``
schemas, the ``ros2`` profile: what ``ros2 bag``, RViz through ``ros2 bag play`` and Foxglove read). Reading
decodes every message with the schema stored in the bag. Both need the ``ros2`` extra.

A message's time is its ``header.stamp`` (the sensor's time), not the time the recorder logged it.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motlee_graph.extras import require
from motlee_graph.outputs import AtomicFile

from .convert import matrix_from_pose
from .msgdefs import full_name, schema_text, short_name

__all__ = [
    "BagMessage",
    "BagSet",
    "BagWriter",
    "StaticTransforms",
    "stamp_of",
    "time_of",
]

FEATURE = "reading and writing ROS 2 bags"


def stamp_of(time: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return float(time.sec) + 1e-9 * float(time.nanosec)


def time_of(stamp: float) -> dict[str, int]:
    """A ``builtin_interfaces/Time`` dict for ``stamp`` [s], to the nanosecond."""
    ns = round(stamp * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(stamp: float, frame_id: str) -> dict[str, Any]:
    return {"stamp": time_of(stamp), "frame_id": frame_id}


class BagWriter:
    """A ROS 2 MCAP bag: ``write(topic, datatype, message_dict, stamp)``; a context manager. The bag is
    written whole or not at all (:class:`motlee_graph.outputs.AtomicFile`; leaving the ``with`` block by an
    exception removes it), and never over one of ``inputs``."""

    def __init__(self, path: str | Path, inputs: Iterable[str | Path | None] = ()):
        writer = require("mcap_ros2.writer", "ros2", FEATURE)
        self.path = Path(path)
        self._atomic = AtomicFile(self.path, inputs)
        self._file = self._atomic.stream
        self._writer = writer.Writer(self._file)
        self._schemas: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self.message_count = 0

    def write(self, topic: str, datatype: str, message: dict, stamp: float) -> None:
        name = full_name(datatype)
        if self._types.setdefault(topic, name) != name:
            raise ValueError(f"{self.path}: topic {topic} already has type {self._types[topic]}, not {name}")
        schema = self._schemas.get(name)
        if schema is None:
            schema = self._schemas[name] = self._writer.register_msgdef(name, schema_text(name))
        ns = round(stamp * 1e9)
        self._writer.write_message(topic, schema, message, log_time=ns, publish_time=ns, sequence=self.message_count)
        self.message_count += 1

    def close(self) -> None:
        if not self._atomic.done:
            try:
                self._writer.finish()
                self._atomic.commit()
            finally:
                self._atomic.abort()  # does nothing once committed

    def abort(self) -> None:
        """Give the bag up: nothing is left at ``path`` but what was there before."""
        self._atomic.abort()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


@dataclass(frozen=True)
class BagMessage:
    """One decoded message: the bag it came from, its topic and type (``pkg/Type``), ``stamp`` (the header's
    stamp where the type has a header, else the log time) and the decoded ``msg``."""

    bag: Path
    topic: str
    datatype: str
    stamp: float
    msg: Any = field(repr=False)


class BagSet:
    """One or more bags read as one: which topics each holds, and their messages in stamp order."""

    def __init__(self, paths: Sequence[str | Path]):
        self._mcap_reader = require("mcap.reader", "ros2", FEATURE)
        self._decoder = require("mcap_ros2.decoder", "ros2", FEATURE)
        self.paths = [Path(p) for p in paths]
        if not self.paths:
            raise ValueError("no bag given")
        self.topics: dict[str, list[tuple[Path, str]]] = defaultdict(list)
        for path in self.paths:
            if not path.is_file():
                raise FileNotFoundError(f"{path}: no such bag file (give the .mcap file of a rosbag2 bag)")
            for topic, datatype in self._channels(path):
                self.topics[topic].append((path, datatype))

    def _channels(self, path: Path) -> list[tuple[str, str]]:
        with path.open("rb") as f:
            try:
                reader = self._mcap_reader.make_reader(f)
                summary = reader.get_summary()
                if summary is None:
                    seen = {}
                    for schema, channel, _ in reader.iter_messages():
                        seen[channel.topic] = schema.name if schema else ""
                    return list(seen.items())
            except Exception as error:
                raise ValueError(f"{path}: not a readable MCAP file ({error})") from None
            return [
                (c.topic, summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "")
                for c in summary.channels.values()
            ]

    def where(self, topic: str) -> str:
        """Which bags hold ``topic``, for messages."""
        return ", ".join(str(p) for p, _ in self.topics.get(topic, ())) or "none of the bags"

    def datatype(self, topic: str) -> str:
        """The topic's type as ``pkg/Type``; ValueError if the topic is in none of the bags, or has two types."""
        entries = self.topics.get(topic)
        if not entries:
            available = ", ".join(sorted(self.topics)) or "none"
            raise ValueError(
                f"topic {topic} is in none of the bags ({', '.join(str(p) for p in self.paths)}); "
                f"they hold: {available}"
            )
        kinds = {short_name(t) for _, t in entries}
        if len(kinds) > 1:
            raise ValueError(f"topic {topic} has several types in {self.where(topic)}: {', '.join(sorted(kinds))}")
        return kinds.pop()

    def require_type(self, topic: str, expected: Iterable[str], role: str) -> str:
        """The topic's type, which must be one of ``expected`` (``pkg/Type``); otherwise a clear error."""
        kind = self.datatype(topic)
        expected = tuple(expected)
        if kind not in expected:
            raise ValueError(
                f"{self.where(topic)}: topic {topic} has type {full_name(kind)}; {role} needs "
                + " or ".join(full_name(e) for e in expected)
            )
        return kind

    def messages(self, topics: Iterable[str]) -> dict[str, list[BagMessage]]:
        """Every message of ``topics`` (from every bag that holds them), each list sorted by stamp."""
        wanted = set(topics)
        out: dict[str, list[BagMessage]] = {t: [] for t in wanted}
        for path in self.paths:
            names = [t for t in wanted if any(p == path for p, _ in self.topics.get(t, ()))]
            if not names:
                continue
            with path.open("rb") as f:
                reader = self._mcap_reader.make_reader(f, decoder_factories=[self._decoder.DecoderFactory()])
                for schema, channel, message, decoded in reader.iter_decoded_messages(topics=names):
                    head = getattr(decoded, "header", None)
                    stamp = stamp_of(head.stamp) if head is not None else message.log_time * 1e-9
                    out[channel.topic].append(BagMessage(path, channel.topic, short_name(schema.name), stamp, decoded))
        for _topic, items in out.items():
            items.sort(key=lambda m: m.stamp)
        return out


class StaticTransforms:
    """A tree of static 3-D transforms (``/tf_static``, or added by hand): ``lookup(target, source)`` is the
    4 x 4 matrix ``T_target_source`` that maps points in ``source`` to ``target``."""

    def __init__(self) -> None:
        self._parent: dict[str, tuple[str, np.ndarray]] = {}  # child -> (parent, T_parent_child)
        self.origin: dict[str, str] = {}

    def add(self, parent: str, child: str, matrix: np.ndarray, origin: str = "") -> None:
        self._parent[child.lstrip("/")] = (parent.lstrip("/"), np.asarray(matrix, dtype=float))
        self.origin[child.lstrip("/")] = origin

    def add_message(self, msg: Any, origin: str = "") -> None:
        """Add every transform of a ``tf2_msgs/TFMessage``."""
        for t in msg.transforms:
            tr, q = t.transform.translation, t.transform.rotation
            self.add(t.header.frame_id, t.child_frame_id, matrix_from_pose((tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w)))

    @property
    def frames(self) -> set[str]:
        return set(self._parent) | {p for p, _ in self._parent.values()}

    def _to_root(self, frame: str) -> tuple[str, np.ndarray]:
        matrix = np.eye(4)
        seen = set()
        while frame in self._parent:
            if frame in seen:
                raise ValueError(f"the static transforms have a loop through frame {frame!r}")
            seen.add(frame)
            parent, t = self._parent[frame]
            matrix = t @ matrix
            frame = parent
        return frame, matrix

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        """``T_target_source``, or None when the two frames are not connected."""
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        root_t, t_root_target = self._to_root(target)
        root_s, t_root_source = self._to_root(source)
        if root_t != root_s or (target not in self.frames) or (source not in self.frames):
            return None
        return np.linalg.inv(t_root_target) @ t_root_source


def is_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
