"""Reading a node's output back, crash-safe, and the merge of a team's node outputs into one output.

A node writes its output with :class:`~motlee_graph.io.frames.FrameWriter` and a crash journal beside it
(``OUT.journal``); :func:`read_node_output` reads the MCAP file, or the journal of a node that died.

:func:`merge_outputs` writes the team's output: the LOG's ``/scenario``, then per LOG frame every robot's
odometry (copied from LOG, so that a frame in which a robot was down still has it), tracks and alignments,
in the order the in-process replay writes them. When a robot ran more than once (restarts), a frame is taken
from its newest run that has it. A merge of a team in which a node died carries the run metadata
``incomplete`` (which node, its exit status), so that it never passes for a whole run.
"""

from __future__ import annotations

import bisect
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..io import LogFormatError, LogReader, read_log, read_run_metadata
from ..io.codec import SCENARIO_TOPIC, decode
from ..io.frames import FrameReport, FrameWriter, journal_path
from ..io.messages import FrameAlignment, Scenario, Tracks
from ..io.reader import STAMP_TOLERANCE

__all__ = ["MergeResult", "NodeOutput", "merge_outputs", "read_node_output"]

logger = logging.getLogger(__name__)


@dataclass
class NodeOutput:
    """What one node run wrote: its scenario and messages, and whether it came from a journal."""

    path: Path
    scenario: Scenario
    tracks: list[Tracks] = field(default_factory=list)
    alignments: list[FrameAlignment] = field(default_factory=list)
    from_journal: bool = False


def read_node_output(path: str | Path) -> NodeOutput:
    """A node's output: the MCAP file when it is complete, else what its journal kept (a node that died)."""
    path = Path(path)
    journal = journal_path(path)
    if not journal.exists():
        log = read_log(path, groundtruth=False)
        out = NodeOutput(path, log.scenario)
        for frame in log.frames:
            out.tracks.extend(frame.tracks.values())
            out.alignments.extend(frame.alignments)
        return out
    scenario = None
    out = None
    with journal.open(encoding="utf-8") as stream:
        for number, line in enumerate(stream, 1):
            try:
                record = json.loads(line)
                topic, data = record["topic"], record["data"]
            except (json.JSONDecodeError, KeyError, TypeError, RecursionError):
                # the last line of a killed node may be cut short (and no line may bring the merge down)
                logger.warning("%s:%d: skipping an unreadable journal line", journal, number)
                continue
            if topic == SCENARIO_TOPIC:
                scenario = decode(topic, data)
                out = NodeOutput(path, scenario, from_journal=True)
                continue
            if out is None:
                raise LogFormatError(str(journal), None, None, "the journal does not start with /scenario")
            message = decode(topic, data, scenario)
            if isinstance(message, Tracks):
                out.tracks.append(message)
            elif isinstance(message, FrameAlignment):
                out.alignments.append(message)
    if out is None:
        raise LogFormatError(str(journal), None, None, "empty journal")
    return out


@dataclass(frozen=True)
class MergeResult:
    """The merged output and, per robot, how many LOG frames it has tracks for."""

    output: Path
    frames: int
    frames_with_tracks: dict[str, int]
    alignments: dict[str, int]
    sources: dict[str, tuple[str, ...]]


def _recorded_method(path: str | Path) -> str | None:
    """The method a node output recorded; None when it has none, or when the node died before its file was
    complete (its journal is what gets merged then)."""
    try:
        return read_run_metadata(path).get("method")
    except (FileNotFoundError, ValueError):
        return None


def _by_frame(node: NodeOutput, robot: str, frame_of) -> tuple[dict[int, Tracks], dict[int, list[FrameAlignment]]]:
    """A node output's tracks and alignments by LOG frame index; every message must be ``robot``'s."""
    tracks: dict[int, Tracks] = {}
    alignments: dict[int, list[FrameAlignment]] = {}
    for message in (*node.tracks, *node.alignments):
        if message.robot != robot:
            what = "tracks" if isinstance(message, Tracks) else "an alignment"
            raise ValueError(f"{node.path}: {what} of {message.robot!r} in the output of {robot!r}")
        if isinstance(message, Tracks):
            tracks[frame_of(message.stamp)] = message
        else:
            alignments.setdefault(frame_of(message.stamp), []).append(message)
    return tracks, alignments


def merge_outputs(
    log: str | Path,
    outputs: Mapping[str, Sequence[str | Path]],
    output: str | Path,
    *,
    incomplete: str | None = None,
) -> MergeResult:
    """Merge node outputs into one spec output for LOG.

    Args:
        log: the input log (its ``/scenario`` and odometry are copied).
        outputs: per robot, its node output files, oldest run first.
        output: the merged MCAP file.
        incomplete: why the team's run is incomplete (e.g. a node that died), stored as the run metadata
            ``incomplete`` of the output (:func:`~motlee_graph.io.read_run_metadata`); None for a whole run.
    """
    robots = LogReader(log, groundtruth=False).scenario.robots
    data = read_log(log, groundtruth=False, topics=[f"/{r}/odometry" for r in robots])
    scenario = data.scenario
    stamps = [frame.stamp for frame in data.frames]
    unknown = set(outputs) - set(scenario.robots)
    if unknown:
        raise ValueError(f"outputs for robots that are not in the scenario: {sorted(unknown)}")

    def frame_of(stamp: float, where: str) -> int:
        i = bisect.bisect_left(stamps, stamp - STAMP_TOLERANCE)
        if i < len(stamps) and abs(stamps[i] - stamp) <= STAMP_TOLERANCE:
            return i
        raise ValueError(f"{where}: stamp {stamp:.9f} is not a frame of {log}")

    tracks: dict[str, dict[int, Tracks]] = {r: {} for r in scenario.robots}
    alignments: dict[str, dict[int, list[FrameAlignment]]] = {r: {} for r in scenario.robots}
    for robot, paths in outputs.items():
        for path in paths:  # oldest first: newer runs overwrite the frames they have
            node = read_node_output(path)
            if node.scenario != scenario:
                raise ValueError(f"{path}: its /scenario differs from the one of {log}")
            run_tracks, run_alignments = _by_frame(node, robot, lambda stamp, p=path: frame_of(stamp, str(p)))
            tracks[robot].update(run_tracks)
            for index in run_tracks:
                alignments[robot].pop(index, None)
            alignments[robot].update(run_alignments)
    out_path = Path(output)
    # the merged output says which method made it when every node output agrees
    methods = {_recorded_method(p) for paths in outputs.values() for p in paths} - {None}
    run = {"method": methods.pop()} if len(methods) == 1 else {}
    if incomplete:
        run["incomplete"] = incomplete
    sources = [log, *(p for paths in outputs.values() for p in paths)]
    with FrameWriter(out_path, scenario, run=run or None, inputs=sources) as writer:  # removed again if this fails
        for index, frame in enumerate(data.frames):
            reports = [FrameReport(tracks[r].get(index), tuple(alignments[r].get(index, ()))) for r in scenario.robots]
            writer.write_frame((frame.odometry.get(r) for r in scenario.robots), reports)
    return MergeResult(
        output=out_path,
        frames=len(data.frames),
        frames_with_tracks={r: len(tracks[r]) for r in scenario.robots},
        alignments={r: sum(len(v) for v in alignments[r].values()) for r in scenario.robots},
        sources={r: tuple(str(p) for p in outputs.get(r, ())) for r in scenario.robots},
    )
