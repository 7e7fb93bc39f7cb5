"""One robot of the team. It talks to the others only through messages (:mod:`motlee_graph.transport.messages`).

Each frame has two phases, as in the synchronous Kalman-Consensus filter:

1. :meth:`Robot.sense` with the robot's odometry and detections: predict and associate (tracker), update
   the landmark map, and return the outgoing messages — a :class:`TrackExchange` for every neighbour
   (transformed with this robot's estimate of T_i^j) and, at the map-sharing rate, a :class:`MapShare`.
2. After the transport has delivered the neighbours' messages with :meth:`Robot.receive`,
   :meth:`Robot.finish_frame` fuses them, updates the aligners and returns the frame's outputs (confirmed
   tracks, and alignment estimates when they changed or at least every ``output_period``).

Bad messages (unknown sender, wrong receiver, a frame other than the current one, unknown type) are
rejected with a logged error and counted in ``rejected``; the robot goes on.

A robot that has had no odometry yet has no local frame: whatever it tracked or sent would be expressed in a
frame of its own invention, and would mislead its neighbours. Until its first odometry it therefore senses
nothing, sends nothing and reports nothing (:attr:`FrameOutput.tracks` is None); it says so once in the log,
counts those frames in ``frames_unreported`` and the messages it received meanwhile in ``rejected``. A robot
that loses its odometry later coasts on its last pose, as before.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .alignment.base import Aligner
from .alignment.correspondences import team_positions
from .alignment.team import TeamAlignment
from .config import Config
from .io.messages import Detections, FrameAlignment, Odometry, Pose, Scenario, Tracks
from .mapping import LandmarkMap
from .tracking import KCFTracker
from .transport.messages import Hello, MapShare, TrackExchange
from .transport.validation import message_problem
from .types import AlignerInput, Sightings, TeamPositions

__all__ = ["FrameOutput", "MessageRejected", "Robot"]

logger = logging.getLogger(__name__)

_STAMP_TOLERANCE = 1e-3


class MessageRejected(ValueError):
    """A message a robot refused; says which robot, from whom, and why."""


@dataclass(frozen=True)
class FrameOutput:
    """What a robot reports for one frame: its confirmed tracks (None: it reports nothing, having had no
    odometry yet), the alignment estimates it writes this frame, and the neighbours whose track exchange it
    fused (in arrival order)."""

    tracks: Tracks | None
    alignments: tuple[FrameAlignment, ...]
    exchanges_from: tuple[str, ...] = ()


class Robot:
    """Robot ``name`` of ``scenario``, with one :class:`Aligner` per neighbour."""

    def __init__(
        self,
        name: str,
        scenario: Scenario,
        config: Config,
        aligners: Mapping[str, Aligner],
        *,
        tracker: KCFTracker | None = None,
        landmark_map: LandmarkMap | None = None,
    ):
        if name not in scenario.robots:
            raise ValueError(f"robot {name!r} is not in the scenario's robots {list(scenario.robots)}")
        self.name = name
        self.scenario = scenario
        self.config = config
        self.neighbors = scenario.neighbors(name)
        missing = set(self.neighbors) - set(aligners)
        extra = set(aligners) - set(self.neighbors)
        if missing or extra:
            raise ValueError(f"{name}: aligners must cover exactly the neighbours {self.neighbors}")
        self.aligners = dict(aligners)
        self.tracker = tracker or KCFTracker(name, config.tracker, object_class=scenario.object_class)
        self.landmark_map = landmark_map or LandmarkMap(name, config.mapping, landmark_class=scenario.landmark_class)
        self.rejected: Counter[str] = Counter()
        self.frames_without_odometry = 0
        self.frames_unreported = 0
        """Frames before the robot's first odometry, in which it reported and sent nothing."""
        self._silent = False
        self._inbox: list[TrackExchange] = []
        self._maps: dict[str, MapShare] = {}
        self._own_map_snapshot = ()
        self._stamp: float | None = None
        self._odometry: Odometry | None = None
        self._frame_open = False
        self._last_share: float | None = None
        self._share_now = False
        self._last_output: dict[str, float] = {}
        self._provisional_from: set[str] = set()
        self._estimates: dict = {}
        self.team = TeamAlignment(name, config.alignment.graph.team)
        """The neighbours' shared alignment estimates, fused into this robot's own (:mod:`.alignment.team`)."""

    # ------------------------------------------------------------------------------------------ phase 1

    def sense(self, stamp: float, odometry: Odometry | None, detections: Detections | None) -> list:
        """Phase 1 of a frame; returns the messages to send."""
        if self._frame_open:
            raise RuntimeError(f"{self.name}: sense() called twice without finish_frame()")
        if odometry is not None and odometry.robot != self.name:
            raise ValueError(f"{self.name}: got odometry of {odometry.robot!r}")
        if detections is not None and detections.robot != self.name:
            raise ValueError(f"{self.name}: got detections of {detections.robot!r}")
        self._frame_open = True
        self._stamp = stamp
        if odometry is None and self._odometry is None:
            return self._stay_silent(stamp)
        items = detections.detections if detections is not None else ()
        if odometry is None:
            self.frames_without_odometry += 1
            logger.warning("%s: no odometry at stamp %.6f; coasting and ignoring its detections", self.name, stamp)
            items = ()
            odometry = self._odometry or Odometry(self.name, stamp, Pose(0.0, 0.0, 0.0), np.zeros((3, 3)))
        self._odometry = odometry
        pose = odometry.pose.to_gtsam()
        direct = {n: aligner.estimate(stamp) for n, aligner in self.aligners.items()}
        estimates = self._team_estimates(stamp, direct, restart=True)
        self._estimates = estimates
        self.tracker.gate_scale = max([1.0, *(e.gate_scale for e in estimates.values())])
        self._provisional_from = {n for n, e in estimates.items() if e.provisional}
        self.tracker.begin_frame(stamp, pose, odometry.covariance, items)
        self.landmark_map.update(stamp, pose, odometry.covariance, items)
        outgoing: list = [
            self.tracker.exchange_for(
                n,
                e.transform,
                e.tracker_covariance,
                odometry.pose,
                coupled=e.coupled,
                smoothed=e.smoothed,
            )
            for n, e in estimates.items()
        ]
        period = self.config.mapping.share_period
        if self._share_now or self._last_share is None or stamp - self._last_share >= period - _STAMP_TOLERANCE:
            self._share_now = False
            self._last_share = stamp
            self._own_map_snapshot = self.landmark_map.entries(consume=True)
            shared = self.team.entries(stamp, estimates) if self.team.config.enabled else ()
            outgoing.append(
                MapShare(self.name, stamp, self._own_map_snapshot, odometry.pose, odometry.covariance, shared)
            )
        return outgoing

    def _team_estimates(self, stamp: float, direct: dict, *, restart: bool) -> dict:
        """The aligners' estimates fused with the team's (:mod:`.alignment.team`); with ``restart``, the pairs
        whose estimate the team contradicts restart their aligner at the team's."""
        estimates, restarts = self.team.refine(stamp, direct)
        if restart:
            for neighbor, route in restarts.items():
                if self.aligners[neighbor].adopt(route.transform, route.covariance, stamp):
                    logger.info(
                        "%s->%s at %.3f: restarting at the team's estimate (%s)", self.name, neighbor, stamp, route.via
                    )
        return estimates

    def _stay_silent(self, stamp: float) -> list:
        """Phase 1 of a frame before the first odometry: nothing to sense in, nothing to send."""
        self.frames_without_odometry += 1
        self.frames_unreported += 1
        self._silent = True
        if self.frames_unreported == 1:
            logger.warning(
                "%s: no odometry yet at stamp %.6f; it reports and sends nothing until its first odometry",
                self.name,
                stamp,
            )
        return []

    def hello(self, stamp: float) -> Hello:
        """The message announcing this robot (after a (re)start)."""
        return Hello(self.name, stamp)

    # ------------------------------------------------------------------------------------------ inbound

    def receive(self, message) -> bool:
        """Accept one message from a neighbour; returns False (and logs, counts) when it is rejected."""
        try:
            self._accept(message)
        except MessageRejected as error:
            reason = str(error)
            self.rejected[reason.split(":", 1)[0]] += 1
            logger.error("%s rejected a message: %s", self.name, reason)
            return False
        return True

    def _accept(self, message) -> None:
        sender = getattr(message, "sender", None)
        if not isinstance(message, TrackExchange | MapShare | Hello):
            raise MessageRejected(f"unknown message type: {type(message).__name__} from {sender!r}")
        if sender not in self.neighbors:
            raise MessageRejected(
                f"unknown sender: {sender!r} is not a neighbour of {self.name} ({list(self.neighbors)})"
            )
        problem = message_problem(message)
        if problem is not None:
            raise MessageRejected(f"bad values: {type(message).__name__} from {sender}: {problem}")
        if isinstance(message, Hello):
            self.tracker.mappings = {k: v for k, v in self.tracker.mappings.items() if k[0] != sender}
            self.team.forget(sender)
            self._share_now = True
            return
        if isinstance(message, MapShare):
            previous = self._maps.get(sender)
            if previous is not None and message.stamp < previous.stamp:
                raise MessageRejected(f"stale map: from {sender} at {message.stamp}, already have {previous.stamp}")
            self._maps[sender] = message
            self.team.observe(message)
            return
        if message.receiver != self.name:
            raise MessageRejected(f"wrong receiver: exchange from {sender} addressed to {message.receiver!r}")
        if not self._frame_open or abs(message.stamp - self._stamp) > _STAMP_TOLERANCE:
            raise MessageRejected(
                f"wrong frame: exchange from {sender} for stamp {message.stamp:.6f}, current frame is "
                f"{self._stamp if self._frame_open else 'closed'}"
            )
        if any(m.sender == sender for m in self._inbox):
            raise MessageRejected(f"duplicate: second exchange from {sender} for stamp {message.stamp:.6f}")
        self._inbox.append(message)

    # ------------------------------------------------------------------------------------------ phase 2

    def finish_frame(self) -> FrameOutput:
        """Phase 2: fuse what arrived, update the aligners, and report."""
        if not self._frame_open:
            raise RuntimeError(f"{self.name}: finish_frame() without sense()")
        stamp = self._stamp
        if self._silent:
            unused = len(self._inbox) + len(self._maps)
            if unused:
                self.rejected["no odometry yet"] += unused  # counted, not logged one by one
            self._inbox, self._maps = [], {}
            self._silent = self._frame_open = False
            return FrameOutput(None, ())
        inbox, self._inbox = self._inbox, []
        self.tracker.fuse(inbox, provisional_from=self._provisional_from)
        by_neighbor: dict[str, list] = {n: [] for n in self.neighbors}
        for correspondence in self.tracker.correspondences:
            by_neighbor[correspondence.neighbor].append(correspondence)
        maps, self._maps = self._maps, {}
        own = Sightings(self.tracker.detections, self.tracker.detection_noise, self._odometry.pose)
        team = None
        if any(aligner.uses_team for aligner in self.aligners.values()):
            team = team_positions(self._estimates, self.tracker.received.odometry)
        for neighbor, aligner in self.aligners.items():
            others = team.without(neighbor) if team is not None and aligner.uses_team else None
            aligner.update(self._aligner_input(stamp, neighbor, own, by_neighbor[neighbor], maps.get(neighbor), others))
        alignments = []
        written = []
        for neighbor, aligner in self.aligners.items():
            last = self._last_output.get(neighbor)
            due = last is None or stamp - last >= self.config.alignment.output_period - _STAMP_TOLERANCE
            if aligner.take_updated() or due:
                written.append(neighbor)
        if written:  # about once a second per pair: the team's routes are worked out only then
            direct = {n: a.estimate(stamp) for n, a in self.aligners.items()}
            estimates, _ = self.team.refine(stamp, direct, pairs=written)
            for neighbor in written:
                estimate = estimates[neighbor]
                covariance = estimate.covariance if estimate.covariance is not None else np.zeros((3, 3))
                alignments.append(
                    FrameAlignment(self.name, neighbor, stamp, Pose.from_gtsam(estimate.transform), covariance)
                )
                self._last_output[neighbor] = stamp
        self._frame_open = False
        tracks = Tracks(self.name, stamp, self.tracker.confirmed_tracks())
        return FrameOutput(tracks, tuple(alignments), tuple(m.sender for m in inbox))

    def _aligner_input(
        self,
        stamp: float,
        neighbor: str,
        own: Sightings,
        correspondences: list,
        share: MapShare | None,
        team: TeamPositions | None = None,
    ) -> AlignerInput:
        """What the aligner of ``neighbor`` learns from this frame (see :class:`AlignerInput`)."""
        received = self.tracker.received
        shared = None
        if neighbor in received.detections:
            shared = Sightings(received.detections[neighbor], received.noise[neighbor], received.odometry.get(neighbor))
        return AlignerInput(
            stamp=stamp,
            odometry=self._odometry,
            correspondences=tuple(correspondences),
            own=own,
            neighbor=shared,
            neighbor_fused=received.fused.get(neighbor) if shared is not None else None,
            own_map=self._own_map_snapshot if share is not None else None,
            neighbor_map=share,
            team=team,
        )
