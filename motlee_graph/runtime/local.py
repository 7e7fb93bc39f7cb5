"""The in-process twin of a networked team with injected message loss, for checks and fast experiments.

:func:`run_team` steps every robot of a log frame by frame like :func:`motlee_graph.replay.replay`, passes
every message through the wire format, and loses a message on a link exactly when the networked run would
(:class:`~motlee_graph.runtime.faults.FaultInjector` decides from the seed, the link, the message kind and
the stamp; partitions too). Delivery then follows the frame barrier's order
(:meth:`~motlee_graph.runtime.barrier.FrameInbox.take`). Without faults it computes what ``replay`` computes;
with drops and partitions it computes what ``motlee-graph launch`` computes when no deadline expires, which
the runtime tests check. Wall-clock faults (delay, jitter) and crashes are not modelled here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from ..config import Config, load_config
from ..io import read_log
from ..io.frames import FrameWriter
from ..replay import make_aligners
from ..robot import Robot
from ..team import Team
from ..transport.base import Transport
from ..transport.wire import decode_message, encode_message
from .barrier import FrameInbox, message_kind
from .faults import FaultConfig, FaultInjector

__all__ = ["TeamResult", "run_team"]


@dataclass(frozen=True)
class TeamResult:
    """Summary of an in-process lossy run."""

    output: Path | None
    frames: int
    wall_time: float
    bytes_sent: dict[str, int]
    lost: dict[str, int]
    delivered: dict[str, int]


def run_team(
    log: str | Path,
    method: str,
    output: str | Path | None = None,
    config: str | Path | dict | Config | None = None,
    faults: FaultConfig | None = None,
    partitions: dict[str, tuple] | None = None,
) -> TeamResult:
    """Run the team of ``log`` in one process with ``faults``.

    ``partitions`` maps a robot to extra :class:`~motlee_graph.runtime.faults.Partition` s of its own (as the
    launcher gives each side of a :class:`~motlee_graph.runtime.launcher.PartitionPlan`).
    """
    cfg = load_config(config)
    faults = faults or FaultConfig()
    data = read_log(log, groundtruth=False)
    scenario = data.scenario
    origin = data.frames[0].stamp
    robots = {n: Robot(n, scenario, cfg, make_aligners(method, n, scenario, cfg)) for n in scenario.robots}
    injectors = {}
    for name in scenario.robots:
        own = FaultConfig(
            drop_probability=faults.drop_probability,
            seed=faults.seed,
            partitions=faults.partitions + tuple((partitions or {}).get(name, ())),
        )
        injectors[name] = FaultInjector(own, name, origin)
    bus = LossyWireBus(scenario, injectors)
    team = Team(robots, bus)
    writer = FrameWriter(output, scenario, run={"method": method}, inputs=[log]) if output is not None else None
    started = time.perf_counter()
    try:
        for frame in data.frames:
            outputs = team.step(frame)
            if writer is not None:
                writer.write_frame(
                    (frame.odometry.get(name) for name in scenario.robots), (outputs[n] for n in scenario.robots)
                )
    except BaseException:
        if writer is not None:
            writer.abort()  # a failed run leaves no output
        raise
    if writer is not None:
        writer.close()
    return TeamResult(
        output=None if output is None else Path(output),
        frames=len(data.frames),
        wall_time=time.perf_counter() - started,
        bytes_sent=dict(bus.sent),
        lost=dict(bus.lost),
        delivered=dict(bus.delivered),
    )


class LossyWireBus(Transport):
    """Every message through the wire format, lost on a link exactly when the networked run would lose it
    (one :class:`FaultInjector` per receiving robot), delivered in the frame barrier's order."""

    def __init__(self, scenario, injectors: dict[str, FaultInjector]):
        self.neighbors = {n: scenario.neighbors(n) for n in scenario.robots}
        self.injectors = injectors
        self.inboxes = {n: FrameInbox(n, self.neighbors[n]) for n in scenario.robots}
        self.sent = dict.fromkeys(scenario.robots, 0)
        """Bytes sent per robot (a message to several neighbours counts once per neighbour)."""
        self.lost = dict.fromkeys(scenario.robots, 0)
        """Messages lost per receiving robot."""
        self.delivered = dict.fromkeys(scenario.robots, 0)
        """Messages delivered per receiving robot."""

    def open_frame(self, stamp: float) -> None:
        for inbox in self.inboxes.values():
            inbox.open_frame(stamp)

    def publish(self, message) -> None:
        kind = message_kind(message)
        payload = encode_message(message)
        targets = [message.receiver] if kind == "tracks" else list(self.neighbors[message.sender])
        self.sent[message.sender] += len(payload) * len(targets)
        for target in targets:
            if self.injectors[target].verdict(message.sender, kind, message.stamp).lost:
                self.lost[target] += 1
                self.inboxes[target].add_loss(message.sender, kind, message.stamp)
            else:
                self.delivered[target] += 1
                self.inboxes[target].add(decode_message(payload))

    def drain(self, robot: str) -> list:
        return self.inboxes[robot].take()
