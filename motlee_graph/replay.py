"""Replay a recorded log through a team of robot nodes: the spec's replay contract.

``replay(LOG, method, output=OUT)`` runs one :class:`~motlee_graph.robot.Robot` per scenario robot over an
in-process bus, frame by frame, and writes OUT with a copy of ``/scenario`` and of every odometry message,
each robot's ``/<robot>/tracks`` every frame, and its ``/<robot>/alignment/<neighbor>`` estimates. Methods
other than ``groundtruth`` read the log with the ground-truth topics stripped, so they cannot see them.
The resolved config is written beside OUT (``OUT.config.yaml``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from tqdm import tqdm

from .alignment import METHODS
from .alignment.base import Aligner
from .alignment.fixed import FixedAligner, GroundTruthAligner, TruthLookup
from .config import Config, config_file, load_config
from .io import Log, read_log
from .io.frames import FrameWriter, config_path
from .io.messages import Scenario
from .outputs import check_outputs
from .robot import FrameOutput, Robot
from .team import Team
from .transport import InProcessBus

__all__ = ["METHODS", "ReplayResult", "make_aligners", "replay"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayResult:
    """Summary of one replay."""

    method: str
    output: Path | None
    config_path: Path | None
    robots: tuple[str, ...]
    frames: int
    log_duration: float
    wall_time: float
    rejected_messages: dict[str, dict[str, int]] = field(default_factory=dict)
    frames_without_odometry: dict[str, int] = field(default_factory=dict)
    frames_unreported: dict[str, int] = field(default_factory=dict)
    """Per robot, the frames before its first odometry, in which it reported nothing."""
    log_rejections: int = 0
    node_seconds_per_frame: dict[str, float] = field(default_factory=dict)


def make_aligners(
    method: str, robot: str, scenario: Scenario, config: Config, truth: TruthLookup | None = None
) -> dict[str, Aligner]:
    """One aligner per neighbour of ``robot`` for ``method``; ``groundtruth`` needs ``truth``."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    aligners: dict[str, Aligner] = {}
    evidence = None  # the graph aligners of one robot share what they learn about its initial alignments
    for neighbor in scenario.neighbors(robot):
        initial = scenario.initial_transform(robot, neighbor)
        if method == "none":
            aligners[neighbor] = FixedAligner(robot, neighbor, initial)
        elif method == "groundtruth":
            if truth is None:
                raise ValueError("method 'groundtruth' needs the log's ground truth (a truth lookup)")
            aligners[neighbor] = GroundTruthAligner(robot, neighbor, initial, truth)
        elif method in ("arun", "arun-noreactive"):
            from .alignment.arun import ArunAligner

            arun_config = config.alignment.arun
            if method == "arun-noreactive":
                arun_config = replace(arun_config, reactive_gate=False)
            aligners[neighbor] = ArunAligner(robot, neighbor, initial, arun_config)
        else:
            from .alignment.graph import GraphAligner
            from .alignment.trust import PriorEvidence

            if evidence is None:
                evidence = PriorEvidence()
            graph_config = config.alignment.graph
            if method == "graph-nocov":
                graph_config = replace(graph_config, feed_covariance=False)
            aligners[neighbor] = GraphAligner(
                robot, neighbor, initial, graph_config, object_class=scenario.object_class, prior_evidence=evidence
            )
    return aligners


def _read_for(method: str, log: str | Path | Log, lenient: bool) -> Log:
    """The log as ``method`` may see it: with ground truth for ``groundtruth`` only (which then needs it)."""
    wants_truth = method == "groundtruth"
    if isinstance(log, Log):
        if log.has_groundtruth and not wants_truth:
            raise ValueError(f"method {method!r} must not see ground truth; pass a path or a stripped Log")
        data = log
    else:
        data = read_log(log, lenient=lenient, groundtruth=wants_truth)
    if wants_truth and not data.has_groundtruth:
        raise ValueError(f"{data.path}: method 'groundtruth' needs the /groundtruth/poses topic")
    return data


def _truth_lookup(data: Log) -> TruthLookup:
    """The ground truth of each frame of ``data`` by its stamp (for the ``groundtruth`` method only)."""
    table = {f.stamp: (f.groundtruth_poses.poses, f.odometry) for f in data.frames if f.groundtruth_poses is not None}
    return table.get


def replay(
    log: str | Path | Log,
    method: str,
    output: str | Path | None = None,
    config: str | Path | dict | Config | None = None,
    *,
    progress: bool = False,
    lenient: bool = False,
    serialize: bool = False,
    on_frame: Callable[[float, dict[str, FrameOutput], dict[str, Robot]], None] | None = None,
    foxglove: str | Path | None = None,
) -> ReplayResult:
    """Replay ``log`` with alignment ``method`` and write the spec's outputs to ``output`` (if given).

    Args:
        log: path of a spec log, or an already read :class:`~motlee_graph.io.Log` (it must then carry ground
            truth only if ``method`` is ``groundtruth``).
        method: one of :data:`METHODS`.
        output: the output MCAP path; None runs without writing.
        config: YAML path, mapping or :class:`~motlee_graph.config.Config`; None for the defaults.
        progress: show a progress bar (stderr).
        lenient: skip bad log messages with a warning instead of failing.
        serialize: pass every robot-to-robot message through the wire format.
        on_frame: called after every frame with (stamp, outputs per robot, robots), e.g. for visualisation.
        foxglove: also write a Foxglove Studio file there
            (:class:`~motlee_graph.visualization.foxglove_export.FoxgloveExporter`; it reads the log's ground
            truth separately, for drawing only, and sees only the frame outputs).
    """
    # long mostly by its docstring (the public API's arguments); the body is the frame loop and its output
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    config_source = config_file(config) if isinstance(config, str | Path) else None  # a bundled name too
    inputs = [None if isinstance(log, Log) else log, config_source]
    written = [output, None if output is None else config_path(output), foxglove]
    check_outputs(written, inputs)  # before the work: the checks are cheap, the replay is not
    cfg = load_config(config)
    data = _read_for(method, log, lenient)
    scenario = data.scenario
    truth = _truth_lookup(data) if method == "groundtruth" else None
    robots = {
        name: Robot(name, scenario, cfg, make_aligners(method, name, scenario, cfg, truth)) for name in scenario.robots
    }
    team = Team(robots, InProcessBus(scenario, serialize=serialize))
    exporter = None  # before the output is opened: a missing extra must leave no output behind
    if foxglove is not None:
        from .visualization.foxglove_export import FoxgloveExporter

        exporter = FoxgloveExporter(log, foxglove, method=method, lenient=lenient, inputs=inputs)
        on_frame = exporter.chain(on_frame)
    writer = None
    started = time.perf_counter()
    try:
        if output is not None:
            writer = FrameWriter(output, scenario, config=cfg, run={"method": method}, inputs=inputs)
        for frame in tqdm(data.frames, desc=f"replay {method}", unit="frame", disable=not progress, leave=False):
            outputs = team.step(frame)
            if writer is not None:
                writer.write_frame(
                    (frame.odometry.get(name) for name in scenario.robots), (outputs[n] for n in scenario.robots)
                )
            if on_frame is not None:
                on_frame(frame.stamp, outputs, robots)
    except BaseException:
        # a failed run leaves nothing that looks like an output (OUT, OUT.config.yaml, VIZ)
        for partial in (writer, exporter):
            if partial is not None:
                partial.abort()
        raise
    if writer is not None:
        writer.close()
    if exporter is not None:
        exporter.close()
    wall = time.perf_counter() - started
    n_frames = len(data.frames)
    return ReplayResult(
        method=method,
        output=writer.path if writer is not None else None,
        config_path=writer.config_path if writer is not None else None,
        robots=tuple(scenario.robots),
        frames=n_frames,
        log_duration=data.duration,
        wall_time=wall,
        rejected_messages={n: dict(r.rejected) for n, r in robots.items() if r.rejected},
        frames_without_odometry={n: r.frames_without_odometry for n, r in robots.items() if r.frames_without_odometry},
        frames_unreported={n: r.frames_unreported for n, r in robots.items() if r.frames_unreported},
        log_rejections=len(data.rejections),
        node_seconds_per_frame={n: t / max(n_frames, 1) for n, t in team.node_seconds.items()},
    )
