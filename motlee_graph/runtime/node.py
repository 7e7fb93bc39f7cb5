"""One robot as its own process: the log's own sensor topics in, wire messages over a network, its outputs out.

:func:`run_node` reads only ``/<robot>/odometry`` and ``/<robot>/detections`` of the log (standing in for live
sensors; never ground truth), runs the same :class:`~motlee_graph.robot.Robot` as the in-process replay (with
:func:`motlee_graph.replay.make_aligners`), and steps through the log's frames. Each frame:

1. ``Robot.sense`` with the frame's odometry and detections; publish what it returns, map shares and hellos
   before exchanges (see :mod:`motlee_graph.runtime.barrier` for why).
2. The frame barrier: wait until every live neighbour's TrackExchange for this frame is in (or can no longer
   come), at most ``config.node.frame_deadline`` seconds; then go on with what there is. Late messages are
   counted and dropped, early ones kept for their frame (:class:`~motlee_graph.runtime.barrier.FrameInbox`).
3. Deliver the frame's messages with ``Robot.receive``, ``Robot.finish_frame``, and write the outputs.

Without pacing (``pace=0``) a node steps as fast as its barrier lets it; ``pace=1`` keeps to the log's
clock, as a robot with live sensors would.

Restarts: a node started with ``generation`` g >= 1 is a robot coming back after a crash. Its tracker names
new tracks ``<robot>~<g>.<n>``, so no id from before the crash is reused; it waits until a neighbour's
exchange tells it where the team is, starts at that frame, and announces itself with a :class:`Hello` (its
neighbours drop their track-id mappings to it and re-share their maps at their next frame).

Self-crash (``crash_at``, fault injection): the process kills itself with SIGKILL when it reaches that time
of the log, as a crash would, leaving its journal (:mod:`motlee_graph.runtime.output`) behind.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..config import Config, load_config
from ..io import read_log
from ..io.frames import FrameWriter
from ..outputs import write_text
from ..replay import METHODS, make_aligners
from ..robot import Robot
from ..team import Team
from ..tracking import KCFTracker
from ..transport.messages import TrackExchange
from ..transport.zenoh import ZenohSettings
from .barrier import BarrierTransport
from .faults import FaultConfig, FaultInjector
from .peers import PeerGuard

__all__ = ["NodeOptions", "NodeResult", "id_prefix", "run_node", "stats_path"]

logger = logging.getLogger(__name__)


def id_prefix(robot: str, generation: int) -> str:
    """Track-id prefix of a robot's ``generation``-th run: ``r0`` first, then ``r0~1``, ``r0~2``, ..."""
    return robot if generation == 0 else f"{robot}~{generation}"


def stats_path(output: str | Path) -> Path:
    """Where a node writes its :class:`NodeResult` as JSON: ``OUT.stats.json``."""
    output = Path(output)
    return output.with_name(output.name + ".stats.json")


@dataclass(frozen=True)
class NodeOptions:
    """Everything a node run needs.

    Times: ``crash_at`` in seconds after the log's first frame; timeouts in wall-clock seconds.
    """

    robot: str
    log: Path
    output: Path
    method: str = "graph"
    config: str | Path | dict | Config | None = None
    generation: int = 0
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    faults: FaultConfig = field(default_factory=FaultConfig)
    pace: float = 0.0
    startup_timeout: float = 30.0
    join_timeout: float = 30.0
    finish_timeout: float = 10.0
    crash_at: float | None = None
    lenient: bool = False

    def __post_init__(self):
        object.__setattr__(self, "log", Path(self.log))
        object.__setattr__(self, "output", Path(self.output))
        if self.method not in METHODS or self.method == "groundtruth":
            allowed = [m for m in METHODS if m != "groundtruth"]
            raise ValueError(f"method {self.method!r}: a node runs one of {', '.join(allowed)}")
        if self.generation < 0:
            raise ValueError(f"generation must be >= 0, got {self.generation}")
        if self.pace < 0:
            raise ValueError(f"pace must be >= 0, got {self.pace}")


@dataclass(frozen=True)
class NodeResult:
    """Summary of one node run (also written as ``OUT.stats.json``)."""

    robot: str
    generation: int
    method: str
    output: str
    frames: int
    first_stamp: float | None
    last_stamp: float | None
    log_seconds: float
    wall_time: float
    startup_seconds: float
    bytes_sent: dict[str, int]
    messages_sent: dict[str, int]
    bytes_received: int
    messages_received: dict[str, int]
    bytes_per_second: float
    transport_rejected: dict[str, int]
    robot_rejected: dict[str, int]
    peer_rejected: dict[str, int]
    """Messages the peer guard dropped, by reason (:mod:`motlee_graph.runtime.peers`)."""
    isolations: dict[str, int]
    """Per neighbour, how many times it was isolated for sending bad data."""
    injected_losses: dict[str, int]
    late: dict[str, int]
    early: dict[str, int]
    duplicates: dict[str, int]
    deadline_misses: dict[str, int]
    exchanges_applied: dict[str, int]
    barrier_seconds: float
    frames_without_neighbors: int
    link_gaps: dict[str, list[list[float]]]
    """Per neighbour, the ``[start, end)`` intervals (seconds after the log's first frame) of the frames that
    fused no exchange from it (lost, late, partitioned or the neighbour down)."""

    def to_dict(self) -> dict:
        return asdict(self)


def _join(options: NodeOptions, transport, robot: Robot, frames: list, barrier: BarrierTransport) -> int:
    """Wait for the neighbours at startup; a restarted node (generation >= 1) also finds the team's current
    frame and holds what came with it. Returns the index of the first frame to run."""
    up = transport.wait_for_neighbors(options.startup_timeout)
    if options.generation == 0:
        if up != set(robot.neighbors):
            missing = sorted(set(robot.neighbors) - up)
            logger.warning(
                "%s: starting without %s (not up after %.1f s)", robot.name, missing, options.startup_timeout
            )
        return 0
    stamp, barrier.held = _join_stamp(transport, options.join_timeout, barrier.admit)
    if stamp is None:
        logger.warning(
            "%s: no neighbour heard within %.1f s; starting at the first frame", robot.name, options.join_timeout
        )
        return 0
    logger.info("%s (generation %d): rejoining the team at stamp %.6f", robot.name, options.generation, stamp)
    return next((i for i, f in enumerate(frames) if f.stamp >= stamp - 1e-3), len(frames))


def _join_stamp(transport, timeout: float, admit) -> tuple[float | None, list]:
    """A restarted node: the stamp of the first neighbour exchange that reaches it, and what came with it
    (only what ``admit`` lets through: a bad stamp must not make the node jump)."""
    deadline = time.monotonic() + timeout
    held: list = []
    while time.monotonic() < deadline:
        transport.wait(min(0.1, deadline - time.monotonic()))
        held.extend(m for m in transport.drain() if admit(m))
        stamps = [m.stamp for m in held if isinstance(m, TrackExchange)]
        if stamps:
            return max(stamps), held
    return None, held


class _Links:
    """Which neighbours' exchanges each frame fused: counts, frames alone, and the gaps per link."""

    def __init__(self, neighbors, origin: float, period: float):
        self.neighbors, self.origin, self.period = tuple(neighbors), origin, period
        self.applied: Counter[str] = Counter()
        self.alone = 0
        self.gaps: dict[str, list[list[float]]] = {n: [] for n in self.neighbors}
        self._open: dict[str, float] = {}
        self.first_stamp: float | None = None
        self.last_stamp: float | None = None
        self.frames = 0

    def record(self, stamp: float, fused_from: tuple[str, ...]) -> None:
        fused = set(fused_from)
        self.applied.update(fused_from)
        self.alone += bool(self.neighbors) and not fused
        relative = round(stamp - self.origin, 6)
        for neighbor in self.neighbors:
            if neighbor in fused and neighbor in self._open:
                self.gaps[neighbor].append([self._open.pop(neighbor), relative])
            elif neighbor not in fused and neighbor not in self._open:
                self._open[neighbor] = relative
        self.first_stamp = stamp if self.first_stamp is None else self.first_stamp
        self.last_stamp = stamp
        self.frames += 1

    def close(self) -> None:
        """Gaps still open at the end run to the end of the last frame."""
        for neighbor, begin in self._open.items():
            self.gaps[neighbor].append([begin, round(self.last_stamp - self.origin + self.period, 6)])
        self._open = {}

    @property
    def log_seconds(self) -> float:
        return 0.0 if self.first_stamp is None else self.last_stamp - self.first_stamp + self.period


def _own_frames(options: NodeOptions):
    """The log's scenario and the frames that carry this robot's odometry or detections (never ground truth)."""
    name = options.robot
    topics = [f"/{name}/odometry", f"/{name}/detections"]
    data = read_log(options.log, groundtruth=False, lenient=options.lenient, topics=topics)
    if name not in data.scenario.robots:
        raise ValueError(f"robot {name!r} is not in {options.log}'s robots {list(data.scenario.robots)}")
    frames = [f for f in data.frames if name in f.odometry or name in f.detections]
    if not frames:
        raise ValueError(f"{options.log}: no odometry or detections of {name!r}")
    return data.scenario, frames


def _keep_pace(clock: list, stamp: float, pace: float) -> None:
    """Sleep so that the log's clock runs at ``pace`` times the wall clock (``clock``: [wall, stamp] at start)."""
    if pace <= 0:
        return
    if not clock:
        clock.extend((time.monotonic(), stamp))
    wait = clock[0] + (stamp - clock[1]) / pace - time.monotonic()
    if wait > 0:
        time.sleep(wait)


def run_node(options: NodeOptions, transport=None) -> NodeResult:
    """Run robot ``options.robot`` over its log topics, talking over Zenoh.

    ``transport`` replaces the Zenoh transport (it must offer the methods of
    :class:`~motlee_graph.transport.zenoh.ZenohTransport` the loop uses: publish, drain, drain_losses, wait,
    alive_neighbors, wait_for_neighbors, mark_done, wait_until_done, stats); it is not closed.
    """
    cfg = load_config(options.config)
    name = options.robot
    started = time.monotonic()
    scenario, frames = _own_frames(options)
    origin = frames[0].stamp
    prefix = id_prefix(name, options.generation)
    tracker = KCFTracker(name, cfg.tracker, object_class=scenario.object_class, id_prefix=prefix)
    robot = Robot(name, scenario, cfg, make_aligners(options.method, name, scenario, cfg), tracker=tracker)
    own_transport = transport is None
    if own_transport:
        from ..transport.zenoh import ZenohTransport

        faults = FaultInjector(options.faults, name, origin) if options.faults.active else None
        transport = ZenohTransport(scenario, name, options.zenoh, faults=faults)
    guard = PeerGuard(
        name,
        robot.neighbors,
        (frames[0].stamp, frames[-1].stamp),
        window=cfg.node.stamp_window,
        limit=cfg.node.bad_message_limit,
        isolation=cfg.node.isolation_period,
    )
    # every frame of the window may hold an exchange, a map share and a hello per sender
    pending = 3 * (math.ceil(cfg.node.stamp_window * scenario.rate_hz) + 1)
    barrier = BarrierTransport(transport, name, robot.neighbors, cfg.node.frame_deadline, guard, pending)
    team = Team({name: robot}, barrier)
    links = _Links(robot.neighbors, origin, 1.0 / scenario.rate_hz)
    writer = None
    startup = 0.0
    try:
        start = _join(options, transport, robot, frames, barrier)
        startup = time.monotonic() - started
        run = {"method": options.method, "robot": name}
        writer = FrameWriter(options.output, scenario, config=cfg, run=run, journal=True, inputs=[options.log])
        clock: list = []
        for index in range(start, len(frames)):
            frame = frames[index]
            if options.crash_at is not None and frame.stamp - origin >= options.crash_at - 1e-9:
                logger.warning(
                    "%s: crashing on purpose at %.3f s of the log (fault injection)", name, frame.stamp - origin
                )
                os.kill(os.getpid(), signal.SIGKILL)
            _keep_pace(clock, frame.stamp, options.pace)
            if index == start and options.generation > 0:
                barrier.publish(robot.hello(frame.stamp))  # goes out before the frame's messages
            result = team.step(frame)[name]
            links.record(frame.stamp, result.exchanges_from)
            writer.write_frame([frame.odometry.get(name)], [result])
        writer.close()
        writer = None
        transport.mark_done()
        transport.wait_until_done(options.finish_timeout)
    finally:
        if writer is not None:  # the run failed: no output that looks complete (the journal stays)
            writer.abort()
        stats = transport.stats()
        if own_transport:
            transport.close()
    links.close()
    result = _node_result(options, stats, robot, barrier, links, time.monotonic() - started, startup)
    write_text(stats_path(options.output), json.dumps(result.to_dict(), indent=1))
    return result


def _node_result(options, stats: dict, robot: Robot, barrier: BarrierTransport, links: _Links, wall, startup):
    sent = stats.get("bytes_sent", {})
    seconds = links.log_seconds
    return NodeResult(
        robot=options.robot,
        generation=options.generation,
        method=options.method,
        output=str(options.output),
        frames=links.frames,
        first_stamp=links.first_stamp,
        last_stamp=links.last_stamp,
        log_seconds=seconds,
        wall_time=wall,
        startup_seconds=startup,
        bytes_sent=dict(sent),
        messages_sent=dict(stats.get("messages_sent", {})),
        bytes_received=int(stats.get("bytes_received", 0)),
        messages_received=dict(stats.get("messages_received", {})),
        bytes_per_second=sum(sent.values()) / seconds if seconds > 0 else 0.0,
        transport_rejected=dict(stats.get("rejected", {})),
        robot_rejected=dict(robot.rejected),
        peer_rejected=dict(barrier.guard.rejected),
        isolations=dict(barrier.guard.isolations),
        injected_losses=dict(stats.get("lost", {})),
        late=dict(barrier.inbox.late),
        early=dict(barrier.inbox.early),
        duplicates=dict(barrier.inbox.duplicates),
        deadline_misses=dict(barrier.misses),
        exchanges_applied=dict(links.applied),
        barrier_seconds=barrier.barrier_seconds,
        frames_without_neighbors=links.alone,
        link_gaps=links.gaps,
    )
