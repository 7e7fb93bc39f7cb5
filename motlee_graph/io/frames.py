"""Writing a run's output frame by frame: the one writer behind replay, the in-process team and every node.

An output holds, in this order: ``/scenario``; then per frame the robots' ``/<robot>/odometry`` copies, and
each robot's ``/<robot>/tracks`` followed by its ``/<robot>/alignment/<neighbor>`` messages (the log format's
output topics, ``docs/log-format.md``). The resolved config goes beside it (``OUT.config.yaml``).

Nothing that looks complete exists before the run is: OUT and OUT.config.yaml are written under ``.partial``
names (:mod:`motlee_graph.outputs`) and renamed by :meth:`FrameWriter.close`, the config first and OUT last,
and :meth:`FrameWriter.abort` (a failed run) removes both. The run record (:data:`~motlee_graph.io.RUN_METADATA`)
that ``close`` writes says so: ``complete: "true"``, with ``frames`` (how many were written) and ``last_stamp``
(the newest stamp, ``%.9f``), which ``evaluate`` checks against the log.

An MCAP file is only readable once it is closed, and a killed process does not close it, so a writer with
``journal=True`` also appends every message to ``OUT.journal`` (JSON lines of the messages' JSON encoding,
flushed every frame): the crash record of a run that did not finish, kept by ``abort``; a clean close
removes it (see :func:`motlee_graph.runtime.output.read_node_output`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ..config.loader import dump_yaml
from ..outputs import AtomicFile, check_outputs
from .codec import SCENARIO_TOPIC, encode, topic_for
from .messages import FrameAlignment, Odometry, Scenario, Tracks
from .writer import LogWriter

__all__ = ["FrameReport", "FrameWriter", "config_path", "journal_path"]


class Report(Protocol):
    """One robot's report of a frame (e.g. :class:`motlee_graph.robot.FrameOutput`)."""

    tracks: Tracks | None
    alignments: Sequence[FrameAlignment]


@dataclass(frozen=True)
class FrameReport:
    """A robot's report of a frame read back from outputs (``tracks`` None: the robot has none for it)."""

    tracks: Tracks | None
    alignments: tuple[FrameAlignment, ...] = ()


def journal_path(output: str | Path) -> Path:
    """``OUT.journal`` beside ``OUT``."""
    output = Path(output)
    return output.with_name(output.name + ".journal")


def config_path(output: str | Path) -> Path:
    """``OUT.config.yaml`` beside ``OUT.mcap``."""
    output = Path(output)
    return output.with_name(output.stem + ".config.yaml")


class FrameWriter:
    """Writes ``path`` frame by frame (see the module docstring); ``config`` (a Config or mapping) is dumped
    beside it, ``run`` goes into its run metadata (:data:`~motlee_graph.io.RUN_METADATA`). None of the files
    it writes (OUT, OUT.config.yaml, OUT.journal) may be one of ``inputs``
    (:class:`~motlee_graph.outputs.OutputError`)."""

    def __init__(
        self,
        path: str | Path,
        scenario: Scenario,
        *,
        config: Any = None,
        run: Mapping[str, str] | None = None,
        journal: bool = False,
        inputs: Iterable[str | Path | None] = (),
    ):
        self.path = Path(path)
        self.config_path = None if config is None else config_path(self.path)
        inputs = list(inputs)
        check_outputs([self.path, self.config_path, journal_path(self.path) if journal else None], inputs)
        self.frames = 0
        self._config = None
        self._journal = None
        self._writer = LogWriter(self.path, run=run, inputs=inputs)
        try:
            if config is not None:
                self._config = AtomicFile(self.config_path, inputs)
                self._config.stream.write(dump_yaml(config).encode())
            self._writer.write(scenario)
            if journal:
                self._journal = journal_path(self.path).open("w", encoding="utf-8")
                self._journal.write(json.dumps({"topic": SCENARIO_TOPIC, "data": encode(scenario)}) + "\n")
                self._journal.flush()
        except BaseException:
            self.abort()
            raise

    def write_frame(self, odometry: Iterable[Odometry | None], reports: Iterable[Report]) -> None:
        """One frame: the odometry copies (None entries skipped), then per report its tracks and alignments."""
        messages: list = [o for o in odometry if o is not None]
        for report in reports:
            if report.tracks is not None:
                messages.append(report.tracks)
            messages.extend(report.alignments)
        for message in messages:
            self._writer.write(message)
        if self._journal is not None:
            lines = (json.dumps({"topic": topic_for(m), "data": encode(m)}, allow_nan=False) for m in messages)
            self._journal.write("".join(line + "\n" for line in lines))
            self._journal.flush()
        self.frames += 1

    def close(self) -> None:
        """The run is complete: rename the config and then the file into place (the run record says
        complete, with the frame count and last stamp), and remove the journal."""
        newest = self._writer.newest_stamp
        end = {"complete": "true", "frames": str(self.frames), "last_stamp": "" if newest is None else f"{newest:.9f}"}
        try:
            if self._config is not None:
                self._config.commit()
            self._writer.close(run=end)
        except BaseException:
            self.abort()
            raise
        if self._journal is not None:
            self._journal.close()
            journal_path(self.path).unlink(missing_ok=True)
            self._journal = None

    def abort(self) -> None:
        """The run failed: remove the partial file and config (a config already renamed stays: it is only
        renamed right before the file), keep the journal, if any, as the crash record."""
        self._writer.abort()
        if self._config is not None:
            self._config.abort()
        if self._journal is not None:
            self._journal.close()
            self._journal = None

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
