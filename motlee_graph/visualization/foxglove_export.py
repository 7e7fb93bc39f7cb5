"""Export a replay as a Foxglove MCAP file (foxglove-sdk well-known schemas, protobuf encoded).

:class:`FoxgloveExporter` is an ``on_frame`` callback for :func:`motlee_graph.replay.replay` (or use
``replay(..., foxglove=VIZ)``); :func:`export_output` builds the same file from an existing replay output.
Foxglove Studio opens the file directly; set the 3D panel's display frame to ``world``.

What the file holds (``<r>`` is each robot of the scenario; all stamps are the log's, ``log_time`` =
``round(stamp * 1e9)``):

=============================== ======================== ===========================================================
topic                           schema                   content
=============================== ======================== ===========================================================
``/tf``                         foxglove.FrameTransforms every frame: ``world -> <r>/local -> <r>/body`` and
                                                         ``<r>/local -> <r>/view/<j>/local -> <r>/view/<j>/body``
``/viz/<r>/tracks``             foxglove.SceneUpdate     every frame: delete-all, then one entity per confirmed track
                                                         (frame ``<r>/local``): sphere, 2-sigma ellipse, velocity, label
``/viz/<r>/pose/true``          foxglove.PoseInFrame     every frame with ground truth: ``T_world_body`` (frame world)
``/viz/<r>/pose/believed``      foxglove.PoseInFrame     every frame: ``B_r * T_local_body`` (frame world)
``/viz/<r>/path/true``          foxglove.PosesInFrame    every ``path_period``: recent true poses (frame world)
``/viz/<r>/path/believed``      foxglove.PosesInFrame    every ``path_period``: recent believed poses (frame world)
``/viz/robots``                 foxglove.SceneUpdate     every ``static_period``: a box, heading arrow and name per
                                                         robot, in ``<r>/body`` (frame-locked)
``/viz/groundtruth/objects``    foxglove.SceneUpdate     every frame with ground truth: the tracked class (people) as
                                                         cylinders in ``world``, faded when nobody observes them; any
                                                         class other than the landmark class as grey boxes
``/viz/groundtruth/landmarks``  foxglove.SceneUpdate     every ``static_period`` with ground truth: the landmark class
                                                         (cones), as cones in ``world``
=============================== ======================== ===========================================================

The file's metadata record ``motlee_graph`` holds the scenario name, the method, the robots and their colours.

**Frames.** ``<r>/local -> <r>/body`` is the robot's odometry ``T_local_body``. ``world -> <r>/local`` is the
true placement of the local frame, ``W_T_Li = T_world_body * inv(T_local_body)`` (the scoring protocol's
egocentric view), when ground truth is available in that frame. A track drawn in ``<r>/local`` then lands where
``evaluate`` scores it, so its distance to the true person is what the CLEAR MOT matching sees. Without ground
truth, ``world -> <r>/local`` is the *estimated alignment chain*: the first robot's local frame is placed at its
initial belief ``B_0`` (identity when ``initial_alignment`` is null) and every other robot j, reached from a robot
p by a breadth-first walk of the communication graph, at ``W_T_Lp * T_j^p``, with j's own latest estimate of
``T_j^p`` (``/<j>/alignment/<p>``; the scenario's initial ``T_j^p`` before the first one; identity when neither
exists). ``<r>/view/<j>/local`` is where robot r believes neighbour j's local frame lies,
``T_{Lr,Lj} = inv(T_r^j)`` from r's latest estimate, and ``<r>/view/<j>/body`` puts j's odometry in it: the
gap between ``<r>/view/<j>/body`` and ``<j>/body`` is r's alignment error, seen in the world.

**Believed pose.** A robot has no absolute pose estimate: its odometry ``T_local_body`` lives in its own
local frame, and the alignments are relative (``T_i^j``), so they do not place anyone in the world. The only
thing that places the local frame in a shared frame is the robot's own start belief ``B_i`` (``/scenario``
``initial_alignment``), so the believed pose is ``B_i * T_local_body`` (with ``B_i`` = identity when
``initial_alignment`` is null). The shared frame of the beliefs is drawn as ``world``, which is how the
simulator draws them (the true start poses plus the initial-alignment error), so the gap between the believed
and the true pose is the robot's initial placement error plus its odometry drift.

**Ground truth stays out of the robots.** Methods other than ``groundtruth`` read the log without ground truth.
The exporter reads its own copy of the log's odometry and ground-truth topics (only to draw them) and uses, of
the replay, only the frame outputs passed to its callback (tracks and alignment messages). It never touches the
``Robot`` objects, and nothing flows from it back into the replay.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np

from ..extras import require
from ..io import Log, LogReader, read_log
from ..io.messages import FrameAlignment, GroundTruthObjects, Odometry, Scenario, Tracks
from ..io.reader import STAMP_TOLERANCE
from ..outputs import AtomicFile

__all__ = [
    "ROBOT_COLORS",
    "FoxgloveExporter",
    "FoxgloveOptions",
    "FoxgloveSummary",
    "covariance_ellipse",
    "export_output",
]

logger = logging.getLogger(__name__)

ROBOT_COLORS = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)
"""Matplotlib's tab10 (RGB in [0, 1]); robot k of the scenario gets colour ``k % 10``, also in the plots."""

TF_TOPIC = "/tf"
ROBOTS_TOPIC = "/viz/robots"
GT_OBJECTS_TOPIC = "/viz/groundtruth/objects"
GT_LANDMARKS_TOPIC = "/viz/groundtruth/landmarks"
WORLD = "world"


@dataclass(frozen=True)
class FoxgloveOptions:
    """Drawing options.

    Attributes:
        sigma: the ellipse's scale in standard deviations (2: about 86 % of a 2-D Gaussian's mass).
        ellipse_points: vertices of each covariance ellipse (a closed line loop).
        path_period: how often the path topics are published and sampled [s].
        static_period: how often the static scene (landmarks, robot markers) is published again [s].
        path_history: how much of the past the paths keep [s].
        track_diameter: diameter of a track's marker [m].
        velocity_seconds: the velocity line shows where the track will be after this long [s].
    """

    sigma: float = 2.0
    ellipse_points: int = 24
    path_period: float = 1.0
    static_period: float = 1.0
    path_history: float = 60.0
    track_diameter: float = 0.3
    velocity_seconds: float = 1.0

    def __post_init__(self):
        if not self.sigma > 0:
            raise ValueError(f"FoxgloveOptions.sigma must be > 0, got {self.sigma}")
        if self.ellipse_points < 3:
            raise ValueError(f"FoxgloveOptions.ellipse_points must be >= 3, got {self.ellipse_points}")
        if not self.path_period > 0 or not self.static_period > 0 or not self.path_history >= 0:
            raise ValueError("FoxgloveOptions: path_period and static_period must be > 0, path_history >= 0")


@dataclass(frozen=True)
class FoxgloveSummary:
    """What an export wrote: its path, the number of frames, and messages per topic."""

    path: Path
    frames: int
    has_groundtruth: bool
    messages: Mapping[str, int] = field(default_factory=dict)


def covariance_ellipse(mean, covariance, sigma: float = 2.0, points: int = 36) -> np.ndarray:
    """(points, 2) vertices of the ``sigma``-sigma ellipse of a 2-D Gaussian: ``mean + sigma * V sqrt(L) u``
    for unit vectors u, with ``covariance = V L V^T`` (negative eigenvalues clipped to 0)."""
    mean = np.asarray(mean, dtype=float).reshape(2)
    cov = np.asarray(covariance, dtype=float).reshape(2, 2)
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    scale = vectors * np.sqrt(np.clip(values, 0.0, None))
    angles = np.linspace(0.0, 2.0 * math.pi, points, endpoint=False)
    unit = np.stack([np.cos(angles), np.sin(angles)])
    return mean + sigma * (scale @ unit).T


def _ns(stamp: float) -> int:
    return round(stamp * 1e9)


class FoxgloveExporter:
    """Write a Foxglove MCAP file frame by frame; an ``on_frame`` callback of :func:`~motlee_graph.replay.replay`.

    Args:
        log: the replayed log (path), read here, separately from the replay, for odometry and (if present)
            ground truth; or an already read :class:`~motlee_graph.io.Log`, used as it is.
        path: the Foxglove MCAP file to write (replaced once complete: :class:`~motlee_graph.outputs.AtomicFile`).
        method: the replay's method, recorded in the metadata.
        options: drawing options.
        lenient: read the log leniently (skip bad messages with a warning), as the replay does.
        inputs: files ``path`` must not be (:class:`~motlee_graph.outputs.OutputError`).

    Call it as ``exporter(stamp, outputs)`` after each frame (``outputs``: robot -> FrameOutput), then
    :meth:`close` (or :meth:`abort`, which leaves no file); or use it as a context manager. See the module
    docstring for the topics.
    """

    def __init__(
        self,
        log: str | Path | Log,
        path: str | Path,
        *,
        method: str | None = None,
        options: FoxgloveOptions | None = None,
        lenient: bool = False,
        inputs=(),
    ):
        foxglove = require("foxglove", "viz", "the Foxglove export (--foxglove)")

        self.options = options or FoxgloveOptions()
        if isinstance(log, Log):
            data = log
        else:
            robots = LogReader(log, lenient=lenient, groundtruth=False, topics=()).scenario.robots
            topics = ["/groundtruth/poses", "/groundtruth/objects", *(f"/{r}/odometry" for r in robots)]
            data = read_log(log, lenient=lenient, groundtruth=True, topics=topics)
        self.scenario: Scenario = data.scenario
        self._frames = data.frames
        self._index = 0
        self.has_groundtruth = data.has_groundtruth
        self.path = Path(path)
        self.method = method
        self._context = foxglove.Context()
        self._file = AtomicFile(self.path, [*inputs, None if isinstance(log, Log) else log])
        try:
            self._writer = foxglove.open_mcap(self._file.stream, context=self._context)
        except BaseException:
            self._file.abort()
            raise
        self._closed = False
        self._channels: dict[str, object] = {}
        self._counts: dict[str, int] = {}
        self.frames = 0
        robots = self.scenario.robots
        self.colors = {r: ROBOT_COLORS[k % len(ROBOT_COLORS)] for k, r in enumerate(robots)}
        beliefs = self.scenario.initial_alignment or {}
        self._beliefs = {r: beliefs[r].to_gtsam() if r in beliefs else gtsam.Pose2() for r in robots}
        self._odometry: dict[str, Odometry] = {}
        self._alignments: dict[tuple[str, str], FrameAlignment] = {}
        history = max(1, round(self.options.path_history / self.options.path_period) + 1)
        self._paths: dict[str, dict[str, deque]] = {
            r: {"true": deque(maxlen=history), "believed": deque(maxlen=history)} for r in robots
        }
        self._last_path: float | None = None
        self._last_static: float | None = None
        self._write_metadata(method)

    def _write_metadata(self, method: str | None) -> None:
        """The file's ``motlee_graph`` metadata record: the scenario, the method and each robot's colour."""
        robots = self.scenario.robots
        self._writer.write_metadata(
            "motlee_graph",
            {
                "scenario": self.scenario.name,
                "method": method or "",
                "robots": ",".join(robots),
                "object_class": self.scenario.object_class,
                "landmark_class": self.scenario.landmark_class or "",
                "groundtruth": str(self.has_groundtruth).lower(),
                "display_frame": WORLD,
                **{
                    f"color/{r}": "#{:02x}{:02x}{:02x}".format(*(round(255 * c) for c in rgb))
                    for r, rgb in self.colors.items()
                },
            },
        )

    # ------------------------------------------------------------------------------------------ plumbing

    def _channel(self, topic: str, kind: str):
        channel = self._channels.get(topic)
        if channel is None:
            from foxglove import channels

            channel = getattr(channels, f"{kind}Channel")(topic, context=self._context)
            self._channels[topic] = channel
        return channel

    def _log(self, topic: str, kind: str, message, stamp: float) -> None:
        self._channel(topic, kind).log(message, log_time=_ns(stamp))
        self._counts[topic] = self._counts.get(topic, 0) + 1

    def _frame_at(self, stamp: float):
        """The exporter's own frame at ``stamp`` (None when its copy of the log has none)."""
        frames = self._frames
        while self._index < len(frames) and frames[self._index].stamp < stamp - STAMP_TOLERANCE:
            self._index += 1
        if self._index < len(frames) and abs(frames[self._index].stamp - stamp) <= STAMP_TOLERANCE:
            return frames[self._index]
        return None

    # ------------------------------------------------------------------------------------------ per frame

    def __call__(self, stamp: float, outputs: Mapping, robots=None) -> None:
        """Draw one frame: ``outputs`` maps robot -> :class:`~motlee_graph.robot.FrameOutput` (or anything with
        ``tracks`` and ``alignments``). ``robots`` (the replay's Robot objects) is accepted and ignored."""
        if self._closed:
            raise RuntimeError(f"{self.path}: FoxgloveExporter is closed")
        frame = self._frame_at(stamp)
        if frame is not None:
            self._odometry.update(frame.odometry)
        for output in outputs.values():
            for alignment in output.alignments:
                self._alignments[(alignment.robot, alignment.neighbor)] = alignment
        truth = frame.groundtruth_poses.poses if frame is not None and frame.groundtruth_poses is not None else {}
        placements = self._placements(truth)
        self._log_transforms(stamp, placements)
        for robot in self.scenario.robots:
            output = outputs.get(robot)
            if output is not None and output.tracks is not None:  # None: the robot reports nothing yet
                self._log_tracks(stamp, output.tracks)
            self._log_poses(stamp, robot, truth.get(robot))
        static_due = (
            self._last_static is None or stamp - self._last_static >= self.options.static_period - STAMP_TOLERANCE
        )
        if static_due:
            self._last_static = stamp
            self._log_robots(stamp)
        if frame is not None and frame.groundtruth_objects is not None:
            self._log_objects(stamp, frame.groundtruth_objects, landmarks=static_due)
        if self._last_path is None or stamp - self._last_path >= self.options.path_period - STAMP_TOLERANCE:
            self._last_path = stamp
            self._log_paths(stamp)
        self.frames += 1

    def chain(self, callback: Callable | None) -> Callable:
        """An ``on_frame`` callback that draws the frame, then calls ``callback`` (if any)."""

        def on_frame(stamp, outputs, robots):
            self(stamp, outputs, robots)
            if callback is not None:
                callback(stamp, outputs, robots)

        return on_frame

    def _local_body(self, robot: str) -> gtsam.Pose2:
        odometry = self._odometry.get(robot)
        return odometry.pose.to_gtsam() if odometry is not None else gtsam.Pose2()

    def _alignment(self, robot: str, neighbor: str) -> gtsam.Pose2 | None:
        """Robot's latest estimate of ``T_robot^neighbor``, else the scenario's initial one."""
        message = self._alignments.get((robot, neighbor))
        if message is not None:
            return message.transform.to_gtsam()
        return self.scenario.initial_transform(robot, neighbor)

    def _placements(self, truth: Mapping) -> dict[str, gtsam.Pose2]:
        """``W_T_Li`` per robot: the truth where the frame has it, else the estimated alignment chain."""
        robots = self.scenario.robots
        chain: dict[str, gtsam.Pose2] = {}
        if any(r not in truth for r in robots):
            for root in robots:  # a breadth-first walk per connected component
                if root in chain:
                    continue
                chain[root] = self._beliefs[root]
                queue = deque([root])
                while queue:
                    parent = queue.popleft()
                    for child in self.scenario.neighbors(parent):
                        if child in chain:
                            continue
                        t_child_parent = self._alignment(child, parent)  # T_j^p = T_{Lp,Lj}
                        chain[child] = chain[parent].compose(t_child_parent or gtsam.Pose2())
                        queue.append(child)
        placements = {}
        for robot in robots:
            if robot in truth:
                placements[robot] = truth[robot].to_gtsam().compose(self._local_body(robot).inverse())
            else:
                placements[robot] = chain[robot]
        return placements

    # ------------------------------------------------------------------------------------------ messages

    def _log_transforms(self, stamp: float, placements: Mapping[str, gtsam.Pose2]) -> None:
        from foxglove.messages import FrameTransforms

        transforms = []
        for robot in self.scenario.robots:
            local, body = f"{robot}/local", f"{robot}/body"
            transforms.append(_transform(stamp, WORLD, local, placements[robot]))
            transforms.append(_transform(stamp, local, body, self._local_body(robot)))
            for neighbor in self.scenario.neighbors(robot):
                estimate = self._alignment(robot, neighbor)
                if estimate is None:
                    continue
                view = f"{robot}/view/{neighbor}/local"
                transforms.append(_transform(stamp, local, view, estimate.inverse()))
                transforms.append(_transform(stamp, view, f"{robot}/view/{neighbor}/body", self._local_body(neighbor)))
        self._log(TF_TOPIC, "FrameTransforms", FrameTransforms(transforms=transforms), stamp)

    def _log_tracks(self, stamp: float, tracks: Tracks) -> None:
        # long mostly by the SDK's message classes and fields: one scene entity per track (position, 2-sigma
        # ellipse, velocity, label), built where the SDK's imports are
        from foxglove.messages import (
            KeyValuePair,
            LinePrimitive,
            LinePrimitiveLineType,
            SceneEntity,
            SpherePrimitive,
            TextPrimitive,
            Vector3,
        )

        robot, opts = tracks.robot, self.options
        frame_id = f"{robot}/local"
        rgb = self.colors.get(robot, ROBOT_COLORS[-1])
        entities = []
        for track in tracks.tracks:
            x, y = (float(v) for v in track.position)
            vx, vy = (float(v) for v in track.velocity)
            ellipse = covariance_ellipse(track.position, track.covariance[:2, :2], opts.sigma, opts.ellipse_points)
            entities.append(
                SceneEntity(
                    timestamp=_timestamp(stamp),
                    frame_id=frame_id,
                    id=f"{robot}/{track.id}",
                    metadata=[
                        KeyValuePair(key="robot", value=robot),
                        KeyValuePair(key="track", value=track.id),
                        KeyValuePair(key="sigma_xy", value=_sigma_text(track.covariance[:2, :2])),
                    ],
                    spheres=[
                        SpherePrimitive(
                            pose=_pose(x, y, 0.0, z=0.05),
                            size=Vector3(x=opts.track_diameter, y=opts.track_diameter, z=0.1),
                            color=_color(rgb, 0.9),
                        )
                    ],
                    lines=[
                        LinePrimitive(
                            type=LinePrimitiveLineType.LineLoop,
                            pose=_pose(0.0, 0.0, 0.0, z=0.02),
                            thickness=0.03,
                            points=[_point(px, py) for px, py in ellipse],
                            color=_color(rgb, 0.8),
                        ),
                        LinePrimitive(
                            type=LinePrimitiveLineType.LineList,
                            pose=_pose(0.0, 0.0, 0.0, z=0.05),
                            thickness=0.03,
                            points=[
                                _point(x, y),
                                _point(x + vx * opts.velocity_seconds, y + vy * opts.velocity_seconds),
                            ],
                            color=_color(rgb, 0.8),
                        ),
                    ],
                    texts=[
                        TextPrimitive(
                            pose=_pose(x, y, 0.0, z=0.4),
                            billboard=True,
                            font_size=12.0,
                            scale_invariant=True,
                            color=_color(rgb, 1.0),
                            text=f"{robot}:{track.id}",
                        )
                    ],
                )
            )
        self._log(f"/viz/{robot}/tracks", "SceneUpdate", _scene_update(stamp, entities), stamp)

    def _log_poses(self, stamp: float, robot: str, true_pose) -> None:
        from foxglove.messages import PoseInFrame

        believed = self._beliefs[robot].compose(self._local_body(robot))
        self._sample(robot, "believed", stamp, believed)
        message = PoseInFrame(timestamp=_timestamp(stamp), frame_id=WORLD, pose=_pose2(believed))
        self._log(f"/viz/{robot}/pose/believed", "PoseInFrame", message, stamp)
        if true_pose is not None:
            pose = true_pose.to_gtsam()
            self._sample(robot, "true", stamp, pose)
            message = PoseInFrame(timestamp=_timestamp(stamp), frame_id=WORLD, pose=_pose2(pose))
            self._log(f"/viz/{robot}/pose/true", "PoseInFrame", message, stamp)

    def _sample(self, robot: str, kind: str, stamp: float, pose: gtsam.Pose2) -> None:
        """Keep one pose per ``path_period`` for the paths (the deque drops those older than the history)."""
        samples = self._paths[robot][kind]
        if not samples or stamp - samples[-1][0] >= self.options.path_period - STAMP_TOLERANCE:
            samples.append((stamp, pose))

    def _log_paths(self, stamp: float) -> None:
        from foxglove.messages import PosesInFrame

        for robot, paths in self._paths.items():
            for kind, samples in paths.items():
                if samples:
                    poses = [_pose2(pose) for _, pose in samples]
                    message = PosesInFrame(timestamp=_timestamp(stamp), frame_id=WORLD, poses=poses)
                    self._log(f"/viz/{robot}/path/{kind}", "PosesInFrame", message, stamp)

    def _log_robots(self, stamp: float) -> None:
        from foxglove.messages import ArrowPrimitive, CubePrimitive, SceneEntity, TextPrimitive, Vector3

        entities = []
        for robot in self.scenario.robots:
            rgb = self.colors[robot]
            entities.append(
                SceneEntity(
                    timestamp=_timestamp(stamp),
                    frame_id=f"{robot}/body",
                    id=f"robot/{robot}",
                    frame_locked=True,
                    cubes=[
                        CubePrimitive(
                            pose=_pose(0.0, 0.0, 0.0, z=0.1), size=Vector3(x=0.4, y=0.3, z=0.2), color=_color(rgb, 0.9)
                        )
                    ],
                    arrows=[
                        ArrowPrimitive(
                            pose=_pose(0.0, 0.0, 0.0, z=0.25),
                            shaft_length=0.4,
                            shaft_diameter=0.05,
                            head_length=0.15,
                            head_diameter=0.12,
                            color=_color(rgb, 1.0),
                        )
                    ],
                    texts=[
                        TextPrimitive(
                            pose=_pose(0.0, 0.0, 0.0, z=0.6),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=_color(rgb, 1.0),
                            text=robot,
                        )
                    ],
                )
            )
        self._log(ROBOTS_TOPIC, "SceneUpdate", _scene_update(stamp, entities), stamp)

    def _log_objects(self, stamp: float, objects: GroundTruthObjects, landmarks: bool) -> None:
        from foxglove.messages import CubePrimitive, CylinderPrimitive, SceneEntity, TextPrimitive, Vector3

        tracked, static = [], []
        for item in objects.objects:
            if item.class_name == self.scenario.landmark_class and not landmarks:
                continue
            x, y = (float(v) for v in item.position)
            label = TextPrimitive(
                pose=_pose(x, y, 0.0, z=1.0 if item.class_name == self.scenario.object_class else 0.5),
                billboard=True,
                font_size=11.0,
                scale_invariant=True,
                color=_color((0.2, 0.2, 0.2), 1.0),
                text=item.id,
            )
            common = {"timestamp": _timestamp(stamp), "frame_id": WORLD, "id": f"gt/{item.id}", "texts": [label]}
            if item.class_name == self.scenario.object_class:
                alpha = 0.8 if item.observed_by else 0.25
                body = CylinderPrimitive(
                    pose=_pose(x, y, 0.0, z=0.4),
                    size=Vector3(x=0.4, y=0.4, z=0.8),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=_color((0.3, 0.3, 0.3), alpha),
                )
                tracked.append(SceneEntity(**common, cylinders=[body]))
            elif item.class_name == self.scenario.landmark_class:
                cone = CylinderPrimitive(
                    pose=_pose(x, y, 0.0, z=0.2),
                    size=Vector3(x=0.3, y=0.3, z=0.4),
                    bottom_scale=1.0,
                    top_scale=0.0,
                    color=_color((1.0, 0.45, 0.0), 0.9),
                )
                static.append(SceneEntity(**common, cylinders=[cone]))
            else:
                cube = CubePrimitive(
                    pose=_pose(x, y, 0.0, z=0.15), size=Vector3(x=0.3, y=0.3, z=0.3), color=_color((0.5, 0.5, 0.5), 0.6)
                )
                tracked.append(SceneEntity(**common, cubes=[cube]))
        self._log(GT_OBJECTS_TOPIC, "SceneUpdate", _scene_update(stamp, tracked), stamp)
        if landmarks:
            self._log(GT_LANDMARKS_TOPIC, "SceneUpdate", _scene_update(stamp, static), stamp)

    # ------------------------------------------------------------------------------------------ closing

    def close(self) -> FoxgloveSummary:
        """Finish the file; returns what was written (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                self._writer.close()
                self._file.commit()
            finally:
                self._file.abort()  # does nothing once committed
        return FoxgloveSummary(self.path, self.frames, self.has_groundtruth, dict(self._counts))

    def abort(self) -> None:
        """Give the file up (the replay failed): nothing is left at ``path`` but what was there before."""
        if not self._closed:
            self._closed = True
            try:
                self._writer.close()
            finally:
                self._file.abort()

    def __enter__(self) -> FoxgloveExporter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def export_output(
    log: str | Path,
    output: str | Path | Log,
    path: str | Path,
    *,
    method: str | None = None,
    options: FoxgloveOptions | None = None,
) -> FoxgloveSummary:
    """Build the Foxglove file ``path`` from an existing replay output ``output`` (OUT.mcap) of ``log``,
    without replaying: each OUT frame's tracks and alignment messages are drawn as the replay would."""
    from ..robot import FrameOutput

    out = output if isinstance(output, Log) else read_log(output, groundtruth=False)
    source = None if isinstance(output, Log) else output
    with FoxgloveExporter(log, path, method=method, options=options, inputs=[source]) as exporter:
        for frame in out.frames:
            outputs = {}
            for robot in out.scenario.robots:
                tracks = frame.tracks.get(robot, Tracks(robot, frame.stamp, ()))
                alignments = tuple(a for a in frame.alignments if a.robot == robot)
                outputs[robot] = FrameOutput(tracks, alignments)
            exporter(frame.stamp, outputs)
        return exporter.close()


# ---------------------------------------------------------------------------------------------- helpers


def _timestamp(stamp: float):
    from foxglove.messages import Timestamp

    ns = _ns(stamp)
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _quaternion(theta: float):
    from foxglove.messages import Quaternion

    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _pose(x: float, y: float, theta: float, *, z: float = 0.0):
    from foxglove.messages import Pose, Vector3

    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)), orientation=_quaternion(float(theta)))


def _pose2(pose: gtsam.Pose2):
    return _pose(pose.x(), pose.y(), pose.theta())


def _point(x: float, y: float, z: float = 0.0):
    from foxglove.messages import Point3

    return Point3(x=float(x), y=float(y), z=float(z))


def _color(rgb, alpha: float):
    from foxglove.messages import Color

    r, g, b = rgb
    return Color(r=float(r), g=float(g), b=float(b), a=float(alpha))


def _transform(stamp: float, parent: str, child: str, pose: gtsam.Pose2):
    from foxglove.messages import FrameTransform, Vector3

    return FrameTransform(
        timestamp=_timestamp(stamp),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=float(pose.x()), y=float(pose.y()), z=0.0),
        rotation=_quaternion(float(pose.theta())),
    )


def _scene_update(stamp: float, entities: list):
    """Delete everything the topic showed before ``stamp``, then show ``entities``."""
    from foxglove.messages import SceneEntityDeletion, SceneEntityDeletionType, SceneUpdate

    deletion = SceneEntityDeletion(timestamp=_timestamp(stamp), type=SceneEntityDeletionType.All)
    return SceneUpdate(deletions=[deletion], entities=entities)


def _sigma_text(covariance) -> str:
    values = np.sqrt(np.clip(np.linalg.eigvalsh(np.asarray(covariance, dtype=float)), 0.0, None))
    return f"{values[-1]:.3f},{values[0]:.3f}"
