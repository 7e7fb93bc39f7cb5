"""Writing spec logs: MCAP, message encoding ``json``, schema encoding ``jsonschema``."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from .. import __version__
from ..outputs import AtomicFile
from .codec import SCENARIO_TOPIC, decode, encode, load_schema, plainly_valid, topic_for
from .messages import Scenario
from .reader import RUN_METADATA, STAMP_TOLERANCE

__all__ = ["LogWriter", "stamp_to_ns"]


def stamp_to_ns(stamp: float) -> int:
    """The spec's ``log_time``/``publish_time``: ``round(stamp * 1e9)``."""
    return round(stamp * 1e9)


class LogWriter:
    """Write typed messages to a spec MCAP file.

    ``/scenario`` has no stamp: it is held back and written first, stamped with the first frame's stamp
    (with 0 when no other message follows). Messages must be written in time order: a stamp that goes
    backwards on a topic, or more than :data:`STAMP_TOLERANCE` behind the newest stamp written, raises
    ``ValueError``. With ``validate`` (the default) every message is checked as a reader would check it
    (shipped JSON Schema, finite numbers, symmetric PSD covariances, robot names from the scenario) before
    it is written; a breach raises :class:`~motlee_graph.io.LogFormatError` (a ``ValueError``) naming topic,
    stamp and field, so the writer cannot produce a log that its own reader rejects.

    ``run`` (string keys and values, e.g. ``{"method": "graph"}``) is stored as the MCAP metadata record
    :data:`RUN_METADATA`, which :func:`~motlee_graph.io.read_run_metadata` returns: what produced an output,
    kept inside it (readers of the log format ignore metadata records). The record is written by
    :meth:`close`, which may add keys known only at the end (e.g. that the run completed).

    The file is written atomically (:class:`motlee_graph.outputs.AtomicFile`): under a ``.partial`` name
    until :meth:`close` renames it to ``path``; :meth:`abort`, or leaving the ``with`` block by an exception,
    removes it and leaves ``path`` as it was. ``path`` must not be one of ``inputs`` (nor a directory):
    :class:`~motlee_graph.outputs.OutputError`.

    With ``message_index=False`` the file has no MCAP message-index records (about 16 bytes per message, a
    quarter of a typical compressed log). It stays a valid MCAP file with chunk indexes, statistics and the
    summary: readers that seek by chunk (``mcap.reader.make_reader``, :func:`~motlee_graph.io.read_log`) read
    it completely and in time order, because they decompress whole chunks anyway; only tools that look single
    messages up through the index lose that shortcut.

    Usage::

        with LogWriter("log.mcap") as writer:
            writer.write(scenario)
            writer.write(odometry)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str = "zstd",
        validate: bool = True,
        message_index: bool = True,
        run: Mapping[str, str] | None = None,
        inputs: Iterable[str | Path | None] = (),
    ):
        self.path = Path(path)
        codecs = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in codecs:
            raise ValueError(f"compression must be one of {sorted(codecs)}, got {compression!r}")
        self.validate = validate
        self._file = AtomicFile(self.path, inputs)
        self._stream = self._file.stream
        index_types = IndexType.ALL if message_index else IndexType.ALL & ~IndexType.MESSAGE
        self._writer = Writer(self._stream, compression=codecs[compression], index_types=index_types)
        self._writer.start(profile="", library=f"motlee_graph/{__version__}")
        self._run = None if run is None else {str(k): str(v) for k, v in run.items()}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._last_stamp: dict[str, float] = {}
        self._newest_stamp: float | None = None
        self._scenario: Scenario | None = None
        self._pending_scenario: Scenario | None = None
        self._scenario_written = False
        self.message_count = 0
        self._closed = False

    def _channel(self, topic: str, schema_name: str) -> int:
        if topic not in self._channels:
            if schema_name not in self._schemas:
                schema = json.dumps(load_schema(schema_name)).encode()
                self._schemas[schema_name] = self._writer.register_schema(
                    name=f"motlee_graph.{schema_name}", encoding="jsonschema", data=schema
                )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=self._schemas[schema_name]
            )
        return self._channels[topic]

    def _add(self, topic: str, schema_name: str, payload: dict, stamp: float) -> None:
        try:
            data = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        except ValueError as error:
            raise ValueError(f"{topic} at stamp {stamp}: cannot write a non-finite number ({error})") from None
        ns = stamp_to_ns(stamp)
        self._writer.add_message(self._channel(topic, schema_name), log_time=ns, data=data, publish_time=ns)
        self.message_count += 1

    def write(self, message) -> None:
        """Write one typed message (Scenario, Odometry, Detections, GroundTruth*, Tracks, FrameAlignment)."""
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        if isinstance(message, Scenario):
            if self._scenario is not None:
                raise ValueError(f"{self.path}: /scenario written twice")
            if self.validate:
                decode(SCENARIO_TOPIC, encode(message))
            self._scenario = self._pending_scenario = message
            return
        topic = topic_for(message)
        if self._scenario is None:
            raise ValueError(f"{self.path}: write /scenario before {topic}")
        stamp = float(message.stamp)
        payload = encode(message)
        if self.validate and not plainly_valid(topic, message, payload, self._scenario):
            decode(topic, payload, self._scenario)  # the reader's own checks decide, and name the breach
        last = self._last_stamp.get(topic)
        if last is not None and stamp < last:
            raise ValueError(f"{topic}: stamp {stamp} goes backwards (previous {last})")
        if self._newest_stamp is not None and stamp < self._newest_stamp - STAMP_TOLERANCE:
            raise ValueError(f"{topic}: stamp {stamp} is older than a message already written ({self._newest_stamp})")
        if self._pending_scenario is not None:
            self._add(SCENARIO_TOPIC, "Scenario", encode(self._pending_scenario), stamp)
            self._pending_scenario = None
            self._scenario_written = True
        self._last_stamp[topic] = stamp
        self._newest_stamp = stamp if self._newest_stamp is None else max(self._newest_stamp, stamp)
        self._add(topic, type(message).__name__, payload, stamp)

    @property
    def newest_stamp(self) -> float | None:
        """The newest stamp written so far (None before the first stamped message)."""
        return self._newest_stamp

    def close(self, run: Mapping[str, str] | None = None) -> None:
        """Finish the file and rename it to ``path``. ``run`` adds keys to the run record (and makes one
        if the writer was given none)."""
        if self._closed:
            return
        try:
            if self._pending_scenario is not None:
                self._add(SCENARIO_TOPIC, "Scenario", encode(self._pending_scenario), 0.0)
                self._pending_scenario = None
            if self._run is not None or run is not None:
                record = {**(self._run or {}), **{str(k): str(v) for k, v in (run or {}).items()}}
                self._writer.add_metadata(RUN_METADATA, {"motlee_graph": __version__, **record})
            self._writer.finish()
            self._file.commit()
        finally:
            self._closed = True
            self._file.abort()  # does nothing once committed

    def abort(self) -> None:
        """Give the file up: remove what was written, leave ``path`` as it was."""
        self._closed = True
        self._file.abort()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
