"""``import_ros2``: rosbag2 MCAP files of a robot team -> a spec log (``docs/log-format.md``).

**One frame clock.** The log's frames are ``t_k = t_0 + k / rate_hz`` over the time every robot's odometry
(and ground truth, when given) covers. The grid's phase is the circular mean of the stamps of the detection
topics that run at the frame rate, so that detections sit as close to their frame as they can. Per robot and
frame:

* **odometry** is interpolated on SE(2) to ``t_k`` (``T(t) = T_a Exp(alpha Log(inv(T_a) T_b))``) and its
  covariance linearly in the ROS parent-frame convention, then converted to the log's right perturbation
  (:mod:`.convert`);
* **detections**: of each detection topic, the message nearest to ``t_k`` within ``tolerance`` (default half
  a frame) belongs to frame k (others of the same frame are counted as dropped). Its detections, in the body
  frame at their own stamp ``t_d``, are moved into the body frame at ``t_k`` with the odometry interpolated
  to both stamps, ``p_k = inv(T(t_k)) T(t_d) p_d``; the robot's own motion in between is thus undone, and
  for the tracked class the covariance grows by ``(object_speed_std (t_k - t_d))^2 I`` for the object's;
* **ground truth** (optional): each robot's ``geometry_msgs/PoseStamped`` interpolated on SE(2), the objects'
  positions linearly (or fixed), and ``observed_by`` from the config's visibility model.

Detections come from ``vision_msgs/Detection3DArray`` (positions and covariance transformed through the
static transforms), ``vision_msgs/Detection2DArray`` with ``sensor_msgs/CameraInfo`` (:mod:`frontends.camera`)
or ``sensor_msgs/PointCloud2`` (cones, :mod:`frontends.pointcloud`). Problems are errors that name the bag,
the topic and the stamp.
"""

from __future__ import annotations

import logging
import math
import sys
from bisect import bisect_left
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np
from tqdm import tqdm

from motlee_graph.io import (
    Detection,
    Detections,
    GroundTruthObject,
    GroundTruthObjects,
    GroundTruthPoses,
    LogWriter,
    Odometry,
    Pose,
    Scenario,
)

from .bag import BagMessage, BagSet, StaticTransforms
from .config import DetectionSource, ImportConfig, RobotSource, Visibility, load_import_config
from .convert import interpolate_pose, planar_covariance, ros_to_body_covariance, yaw_from_quaternion

__all__ = ["ImportResult", "PoseTrack", "import_ros2"]

logger = logging.getLogger(__name__)

ODOMETRY = ("nav_msgs/Odometry",)
POSE = ("geometry_msgs/PoseStamped",)
DETECTION_TYPES = ("vision_msgs/Detection3DArray", "vision_msgs/Detection2DArray", "sensor_msgs/PointCloud2")
CAMERA_INFO = ("sensor_msgs/CameraInfo",)
IMAGE = ("sensor_msgs/Image",)
TF_STATIC = "/tf_static"


def _at(msg: BagMessage) -> str:
    return f"{msg.bag}: {msg.topic} at stamp {msg.stamp:.9f}"


class PoseTrack:
    """SE(2) poses over time (sorted stamps), interpolated on the geodesic; with optional 3 x 3 covariances
    interpolated linearly."""

    def __init__(self, stamps, poses, covariances=None, label: str = ""):
        self.stamps = np.asarray(stamps, dtype=float)
        self.poses = [gtsam.Pose2(*p) for p in poses]
        self.covariances = None if covariances is None else np.asarray(covariances, dtype=float)
        self.label = label
        if len(self.stamps) == 0:
            raise ValueError(f"{label}: no messages")

    @property
    def start(self) -> float:
        return float(self.stamps[0])

    @property
    def end(self) -> float:
        return float(self.stamps[-1])

    def _bracket(self, t: float) -> tuple[int, float]:
        if t < self.stamps[0] - 1e-9 or t > self.stamps[-1] + 1e-9:
            raise ValueError(f"{self.label}: stamp {t:.9f} is outside [{self.start:.9f}, {self.end:.9f}]")
        i = min(max(int(np.searchsorted(self.stamps, t, side="right")) - 1, 0), len(self.stamps) - 2)
        if len(self.stamps) == 1:
            return 0, 0.0
        span = self.stamps[i + 1] - self.stamps[i]
        return i, float(np.clip((t - self.stamps[i]) / span, 0.0, 1.0)) if span > 0 else 0.0

    def pose(self, t: float) -> gtsam.Pose2:
        i, a = self._bracket(t)
        if len(self.poses) == 1:
            return self.poses[0]
        return interpolate_pose(self.poses[i], self.poses[i + 1], a)

    def covariance(self, t: float) -> np.ndarray:
        i, a = self._bracket(t)
        if len(self.stamps) == 1:
            return self.covariances[0]
        return (1 - a) * self.covariances[i] + a * self.covariances[i + 1]


@dataclass
class ImportResult:
    path: Path
    bags: tuple[Path, ...]
    robots: tuple[str, ...]
    frames: int
    rate_hz: float
    start: float
    duration: float
    detections: dict = field(default_factory=dict)  # robot -> Counter(class)
    messages: dict = field(default_factory=dict)  # topic -> Counter(used, dropped, outside, off-grid)
    groundtruth: bool = False

    def summary(self) -> str:
        lines = [
            f"wrote {self.path}: {len(self.robots)} robots ({', '.join(self.robots)}), {self.frames} frames at "
            f"{self.rate_hz:g} Hz ({self.duration:.1f} s from stamp {self.start:.3f}), ground truth "
            f"{'yes' if self.groundtruth else 'no'}; from {', '.join(str(b) for b in self.bags)}"
        ]
        for robot in self.robots:
            counts = self.detections.get(robot, Counter())
            lines.append(f"  {robot}: detections {dict(sorted(counts.items())) or '{}'}")
        for topic, counts in sorted(self.messages.items()):
            lines.append(f"  {topic}: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------ reading topics


def _odometry_track(messages: list[BagMessage], robot: RobotSource) -> tuple[PoseTrack, str, str]:
    if not messages:
        raise ValueError(f"robot {robot.name}: odometry topic {robot.odometry} has no messages")
    stamps, poses, covs = [], [], []
    frame_id = messages[0].msg.header.frame_id.lstrip("/")
    child = messages[0].msg.child_frame_id.lstrip("/")
    for m in messages:
        odom = m.msg
        if odom.child_frame_id.lstrip("/") != child or odom.header.frame_id.lstrip("/") != frame_id:
            raise ValueError(
                f"{_at(m)}: odometry of frame {odom.header.frame_id!r} -> {odom.child_frame_id!r}, but earlier "
                f"messages were {frame_id!r} -> {child!r}"
            )
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        values = (p.x, p.y, q.x, q.y, q.z, q.w)
        cov = planar_covariance(list(odom.pose.covariance))
        if not all(math.isfinite(v) for v in values) or not np.isfinite(cov).all():
            raise ValueError(f"{_at(m)}: odometry has a non-finite pose or covariance")
        if stamps and m.stamp <= stamps[-1]:
            if abs(m.stamp - stamps[-1]) < 1e-9:
                continue  # a repeated message
            raise ValueError(f"{_at(m)}: odometry stamps go backwards")
        stamps.append(m.stamp)
        poses.append((p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
        covs.append(0.5 * (cov + cov.T))  # parent axes (converted per frame), or already the body's (child)
    base = robot.base_frame or child
    if robot.base_frame and child and robot.base_frame != child:
        raise ValueError(
            f"{_at(messages[0])}: odometry is of frame {child!r} but robots.{robot.name}.base_frame is "
            f"{robot.base_frame!r}"
        )
    return PoseTrack(stamps, poses, covs, f"{messages[0].bag}: {robot.odometry}"), base, frame_id


def _pose_track(messages: list[BagMessage], topic: str, label: str) -> PoseTrack:
    if not messages:
        raise ValueError(f"{label}: topic {topic} has no messages")
    stamps, poses = [], []
    for m in messages:
        p, q = m.msg.pose.position, m.msg.pose.orientation
        if stamps and m.stamp <= stamps[-1]:
            if abs(m.stamp - stamps[-1]) < 1e-9:
                continue
            raise ValueError(f"{_at(m)}: stamps go backwards")
        stamps.append(m.stamp)
        poses.append((p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
    return PoseTrack(stamps, poses, None, f"{messages[0].bag}: {topic}")


# --------------------------------------------------------------------------------------------- front ends


class _Frames:
    """Static transforms into one robot's base frame, with errors that name where a frame was asked for."""

    def __init__(self, tf: StaticTransforms, base: str):
        self.tf, self.base = tf, base
        self._cache: dict[str, np.ndarray] = {}

    def base_from(self, frame: str, msg: BagMessage) -> np.ndarray:
        frame = (frame or "").lstrip("/")
        if not frame:
            raise ValueError(f"{_at(msg)}: the message has an empty header.frame_id")
        if frame not in self._cache:
            matrix = self.tf.lookup(self.base, frame)
            if matrix is None:
                known = ", ".join(sorted(self.tf.frames | {self.base})) or "none"
                raise ValueError(
                    f"{_at(msg)}: frame {frame!r} does not exist or is not connected to the base frame "
                    f"{self.base!r} (static transforms from /tf_static and static_transforms; known frames: {known})"
                )
            self._cache[frame] = matrix
        return self._cache[frame]


def _best_hypothesis(detection, source: DetectionSource):
    results = list(getattr(detection, "results", []) or [])
    if not results:
        return None
    return max(results, key=lambda r: getattr(getattr(r, "hypothesis", r), "score", 0.0))


def _class_of(hypothesis, source: DetectionSource, default: str, msg: BagMessage) -> str | None:
    if source.class_name is not None:
        return source.class_name
    if hypothesis is None:
        return default
    hyp = getattr(hypothesis, "hypothesis", hypothesis)
    class_id = str(getattr(hyp, "class_id", getattr(hyp, "id", "")))
    if getattr(hyp, "score", 1.0) < source.min_score:
        return None
    return source.classes.get(class_id, class_id or default)


def _detections_3d(msg: BagMessage, source: DetectionSource, frames: _Frames, default: str):
    out = []
    for det in msg.msg.detections:
        frame = getattr(det.header, "frame_id", "") or msg.msg.header.frame_id
        t = frames.base_from(frame or msg.msg.header.frame_id, msg)
        hypothesis = _best_hypothesis(det, source)
        class_name = _class_of(hypothesis, source, default, msg)
        if class_name is None:
            continue
        c = det.bbox.center.position
        point = t[:3, :3] @ np.array([c.x, c.y, c.z]) + t[:3, 3]
        cov3 = np.zeros((3, 3))
        if hypothesis is not None:
            cov3 = np.asarray(list(hypothesis.pose.covariance), float).reshape(6, 6)[:3, :3]
        if not np.isfinite(point).all() or not np.isfinite(cov3).all():
            raise ValueError(f"{_at(msg)}: detection {det.id!r} has a non-finite position or covariance")
        cov = (t[:3, :3] @ cov3 @ t[:3, :3].T)[:2, :2]
        if not np.any(cov):
            cov = source.position_std**2 * np.eye(2)
        out.append((class_name, point[:2], cov))
    return out


class _Camera:
    def __init__(self, source: DetectionSource, infos: list[BagMessage], depth: list[BagMessage] | None):
        self.source = source
        self.infos = infos
        self.depth = depth or []
        self.depth_stamps = [m.stamp for m in self.depth]
        self._models: dict[str, object] = {}

    def model(self, frame: str, msg: BagMessage, frames: _Frames):
        from frontends.camera import CameraModel

        if not self.infos:
            raise ValueError(f"{_at(msg)}: camera_info topic {self.source.camera_info} has no messages")
        info = self.infos[0].msg
        frame = (frame or info.header.frame_id).lstrip("/")
        if frame not in self._models:
            try:
                self._models[frame] = CameraModel.from_camera_info(info, frames.base_from(frame, msg))
            except ValueError as error:
                if "does not exist" in str(error):
                    raise
                raise ValueError(f"{_at(self.infos[0])}: {error}") from None
        return self._models[frame]

    def depth_image(self, stamp: float, tolerance: float):
        if not self.depth:
            return None
        i = bisect_left(self.depth_stamps, stamp)
        best = min((j for j in (i - 1, i) if 0 <= j < len(self.depth)), key=lambda j: abs(self.depth_stamps[j] - stamp))
        return self.depth[best].msg if abs(self.depth_stamps[best] - stamp) <= tolerance else None


def _detections_2d(msg: BagMessage, source: DetectionSource, camera: _Camera, frames: _Frames, default: str, tol):
    from frontends.camera import depth_at, depth_positions, ground_positions

    model = camera.model(msg.msg.header.frame_id, msg, frames)
    items = []
    for det in msg.msg.detections:
        hypothesis = _best_hypothesis(det, source)
        class_name = _class_of(hypothesis, source, default, msg)
        if class_name is None:
            continue
        centre = det.bbox.center
        position = getattr(centre, "position", centre)  # vision_msgs 4: Pose2D.position; 3: geometry_msgs/Pose2D
        u, v = float(position.x), float(position.y)
        bottom = (u, v + 0.5 * float(det.bbox.size_y))
        items.append((class_name, (u, v), bottom if source.image_point == "bottom_center" else (u, v)))
    if not items:
        return []
    out = []
    image = camera.depth_image(msg.stamp, tol)
    if image is not None and (image.width != model.width or image.height != model.height):
        raise ValueError(
            f"{_at(msg)}: depth image {image.width}x{image.height} does not match the camera "
            f"({model.width}x{model.height}); it must be registered to the camera"
        )
    ground = ground_positions(
        model,
        np.array([p for _, _, p in items]),
        source.pixel_std,
        ground_height=source.ground_height,
        tilt_std=source.tilt_std,
        max_range=source.max_range,
    )
    for i, (class_name, centre, _) in enumerate(items):
        depth = depth_at(image, *centre) if image is not None else math.nan
        if math.isfinite(depth):
            est = depth_positions(
                model,
                np.array([centre]),
                np.array([depth]),
                source.pixel_std,
                depth_std=source.depth_std,
                depth_std_per_m2=source.depth_std_per_m2,
            )
            if est.valid[0]:
                out.append((class_name, est.positions[0], est.covariances[0]))
                continue
        if ground.valid[i]:
            out.append((class_name, ground.positions[i], ground.covariances[i]))
    return out


def _detections_cloud(msg: BagMessage, source: DetectionSource, frames: _Frames, default: str):
    from frontends.pointcloud import cloud_points, detect_cones

    t = frames.base_from(msg.msg.header.frame_id, msg)
    try:
        points = cloud_points(msg.msg)
    except ValueError as error:
        raise ValueError(f"{_at(msg)}: {error}") from None
    points = points @ t[:3, :3].T + t[:3, 3]
    result = detect_cones(points, source.cones, sensor_xy=tuple(t[:2, 3]))
    class_name = source.class_name or default
    return [(class_name, c.position, c.covariance) for c in result.cones]


# -------------------------------------------------------------------------------------------- ground truth


def _observed(
    visibility: Visibility | None,
    robots: tuple[str, ...],
    robot_poses: dict[str, gtsam.Pose2],
    position: np.ndarray,
    occluders: list[np.ndarray],
) -> tuple[str, ...]:
    if visibility is None:
        return robots
    seen = []
    for robot in robots:
        pose = robot_poses[robot]
        body = np.asarray(pose.transformTo(gtsam.Point2(*position)), dtype=float)
        r = math.hypot(*body)
        bearing = math.atan2(body[1], body[0])
        offset = math.radians(visibility.heading_offset_deg.get(robot, 0.0))
        off_axis = abs((bearing - offset + math.pi) % (2 * math.pi) - math.pi)
        if not (off_axis <= math.radians(visibility.fov_half_angle_deg) + 1e-12):
            continue
        if not (visibility.min_range <= r <= visibility.max_range):
            continue
        if visibility.occlusion_radius is not None:
            hidden = False
            for other in occluders:
                ob = np.asarray(pose.transformTo(gtsam.Point2(*other)), dtype=float)
                r_o = math.hypot(*ob)
                if r_o >= r:
                    continue
                half = math.asin(min(1.0, visibility.occlusion_radius / max(r_o, 1e-9)))
                if abs((bearing - math.atan2(ob[1], ob[0]) + math.pi) % (2 * math.pi) - math.pi) < half:
                    hidden = True
                    break
            if hidden:
                continue
        seen.append(robot)
    return tuple(seen)


class _ObjectTrack:
    def __init__(self, messages: list[BagMessage], max_gap: float):
        self.stamps = np.array([m.stamp for m in messages])
        self.xy = np.array([[m.msg.pose.position.x, m.msg.pose.position.y] for m in messages]).reshape(-1, 2)
        self.max_gap = max_gap

    def at(self, t: float) -> np.ndarray | None:
        if len(self.stamps) == 0 or t < self.stamps[0] - 1e-9 or t > self.stamps[-1] + 1e-9:
            return None
        i = int(np.searchsorted(self.stamps, t))
        if i < len(self.stamps) and abs(self.stamps[i] - t) < 1e-9:
            return self.xy[i]
        a, b = self.stamps[i - 1], self.stamps[i]
        if b - a > self.max_gap:
            return None
        w = (t - a) / (b - a)
        return (1 - w) * self.xy[i - 1] + w * self.xy[i]


# ------------------------------------------------------------------------------------------------- import


def _circular_phase(stamps: np.ndarray, period: float, origin: float) -> float:
    angles = 2 * math.pi * ((stamps - origin) % period) / period
    mean = math.atan2(np.sin(angles).mean(), np.cos(angles).mean())
    return (mean % (2 * math.pi)) / (2 * math.pi) * period


def import_ros2(
    bags,
    config,
    output,
    *,
    start: float = 0.0,
    duration: float | None = None,
    rate: float | None = None,
    progress: bool = False,
) -> ImportResult:
    """Convert ``bags`` (paths of rosbag2 MCAP files) to the spec log ``output`` with the import ``config``
    (a YAML path, a mapping or an :class:`ImportConfig`)."""
    cfg: ImportConfig = config if isinstance(config, ImportConfig) else load_import_config(config)
    bagset = BagSet(bags if isinstance(bags, (list, tuple)) else [bags])
    names = cfg.robot_names

    # Types first: every missing topic or wrong type is reported before anything is decoded.
    wanted: set[str] = set()
    kinds: dict[str, str] = {}
    for robot in cfg.robots:
        bagset.require_type(robot.odometry, ODOMETRY, f"robots.{robot.name}.odometry")
        wanted.add(robot.odometry)
        if robot.groundtruth:
            bagset.require_type(robot.groundtruth, POSE, f"robots.{robot.name}.groundtruth")
            wanted.add(robot.groundtruth)
        for i, source in enumerate(robot.detections):
            where = f"robots.{robot.name}.detections[{i}]"
            kind = bagset.require_type(source.topic, DETECTION_TYPES, where)
            kinds[source.topic] = kind
            wanted.add(source.topic)
            if kind == "vision_msgs/Detection2DArray":
                if not source.camera_info:
                    raise ValueError(
                        f"{bagset.where(source.topic)}: {source.topic} holds image boxes "
                        f"(vision_msgs/msg/Detection2DArray): {where} needs camera_info "
                        "(a sensor_msgs/CameraInfo topic)"
                    )
                bagset.require_type(source.camera_info, CAMERA_INFO, f"{where}.camera_info")
                wanted.add(source.camera_info)
                if source.depth:
                    bagset.require_type(source.depth, IMAGE, f"{where}.depth")
                    wanted.add(source.depth)
    for obj in cfg.groundtruth_objects:
        if obj.topic:
            bagset.require_type(obj.topic, POSE, f"groundtruth.objects {obj.id}")
            wanted.add(obj.topic)
    if TF_STATIC in bagset.topics:
        bagset.require_type(TF_STATIC, ("tf2_msgs/TFMessage",), "/tf_static")
        wanted.add(TF_STATIC)

    messages = bagset.messages(wanted)
    tf = StaticTransforms()
    for m in messages.get(TF_STATIC, []):
        tf.add_message(m.msg, str(m.bag))
    for parent, child, matrix in cfg.static_transforms:
        tf.add(parent, child, matrix, "import config")

    odometry: dict[str, PoseTrack] = {}
    frames_of: dict[str, _Frames] = {}
    odom_frame: dict[str, str] = {}
    truth: dict[str, PoseTrack] = {}
    for robot in cfg.robots:
        track, base, parent = _odometry_track(messages[robot.odometry], robot)
        odometry[robot.name], odom_frame[robot.name] = track, parent
        frames_of[robot.name] = _Frames(tf, base)
        if robot.groundtruth:
            truth[robot.name] = _pose_track(messages[robot.groundtruth], robot.groundtruth, f"robot {robot.name}")

    # The window every robot covers.
    ranges = []
    for robot in cfg.robots:
        ranges.append((robot.name, odometry[robot.name].label, odometry[robot.name].start, odometry[robot.name].end))
        if robot.name in truth:
            ranges.append((robot.name, truth[robot.name].label, truth[robot.name].start, truth[robot.name].end))
    t_first = max(r[2] for r in ranges)
    t_last = min(r[3] for r in ranges)
    if not t_last > t_first:
        listing = "; ".join(f"{name} ({label}) covers [{a:.9f}, {b:.9f}]" for name, label, a, b in ranges)
        raise ValueError(f"the robots' time ranges do not overlap: {listing}")

    # The frame clock.
    rate_hz = rate or cfg.rate_hz
    detection_topics = [s.topic for r in cfg.robots for s in r.detections]
    if rate_hz is None:
        periods = [np.median(np.diff([m.stamp for m in messages[t]])) for t in detection_topics if len(messages[t]) > 2]
        if not periods:
            raise ValueError("rate_hz is not given (config or --rate) and no detection topic has messages to infer it")
        rate_hz = round(1.0 / float(np.min(periods)), 3)
    period = 1.0 / rate_hz
    tolerance = cfg.tolerance if cfg.tolerance is not None else 0.5 * period
    phase_stamps = []
    for topic in detection_topics:
        stamps = np.array([m.stamp for m in messages[topic]])
        if len(stamps) > 2 and abs(np.median(np.diff(stamps)) - period) < 0.2 * period:
            phase_stamps.append(stamps)
    window_start = t_first + start
    if phase_stamps:
        phase = _circular_phase(np.concatenate(phase_stamps), period, window_start)
        t0 = window_start + phase
    else:
        t0 = window_start
    window_end = t_last if duration is None else min(t_last, window_start + duration)
    count = math.floor((window_end - t0) / period + 1e-9) + 1
    if window_end < t0 or count < 1:
        raise ValueError(
            f"no frame fits between {window_start:.9f} and {window_end:.9f} (the data common to all robots is "
            f"[{t_first:.9f}, {t_last:.9f}]; --start {start:g})"
        )
    stamps = [t0 + k * period for k in range(count)]

    # Detections, frame by frame.
    stats: dict[str, Counter] = defaultdict(Counter)
    per_frame: dict[str, list[list]] = {r: [[] for _ in range(count)] for r in names}
    class_counts: dict[str, Counter] = {r: Counter() for r in names}
    cameras: dict[str, _Camera] = {}
    work = [(robot, source) for robot in cfg.robots for source in robot.detections]
    total = sum(len(messages[s.topic]) for _, s in work)
    bar = tqdm(total=total, desc="import-ros2", unit="msg", disable=not progress or None, file=sys.stderr)
    for robot, source in work:
        kind = kinds[source.topic]
        chosen: dict[int, BagMessage] = {}
        for m in messages[source.topic]:
            k = round((m.stamp - t0) / period)
            if k < 0 or k >= count:
                stats[source.topic]["outside the window"] += 1
            elif abs(m.stamp - stamps[k]) > tolerance:
                stats[source.topic]["beyond the tolerance"] += 1
            elif k in chosen and abs(chosen[k].stamp - stamps[k]) <= abs(m.stamp - stamps[k]):
                stats[source.topic]["dropped (another in the frame)"] += 1
            else:
                if k in chosen:
                    stats[source.topic]["dropped (another in the frame)"] += 1
                chosen[k] = m
        bar.update(len(messages[source.topic]) - len(chosen))
        if kind == "vision_msgs/Detection2DArray" and source.topic not in cameras:
            cameras[source.topic] = _Camera(
                source, messages[source.camera_info], messages[source.depth] if source.depth else None
            )
        default = cfg.landmark_class if kind == "sensor_msgs/PointCloud2" and cfg.landmark_class else cfg.object_class
        track = odometry[robot.name]
        frames = frames_of[robot.name]
        for k, m in sorted(chosen.items()):
            if kind == "vision_msgs/Detection3DArray":
                found = _detections_3d(m, source, frames, default)
            elif kind == "vision_msgs/Detection2DArray":
                found = _detections_2d(m, source, cameras[source.topic], frames, default, tolerance)
            else:
                found = _detections_cloud(m, source, frames, default)
            stats[source.topic]["used"] += 1
            bar.update(1)
            if not found:
                continue
            t_k = stamps[k]
            dt = m.stamp - t_k
            moved = track.pose(t_k).between(track.pose(min(max(m.stamp, track.start), track.end)))
            c, s = math.cos(moved.theta()), math.sin(moved.theta())
            rot = np.array([[c, -s], [s, c]])
            for class_name, position, cov in found:
                p = rot @ np.asarray(position) + np.array([moved.x(), moved.y()])
                cv = rot @ np.asarray(cov) @ rot.T
                if class_name == cfg.object_class:
                    cv = cv + (cfg.object_speed_std * dt) ** 2 * np.eye(2)
                per_frame[robot.name][k].append(Detection(class_name, p, 0.5 * (cv + cv.T)))
                class_counts[robot.name][class_name] += 1
    bar.close()

    # Ground truth objects.
    objects = []
    for obj in cfg.groundtruth_objects:
        objects.append((obj, _ObjectTrack(messages[obj.topic], cfg.max_gap) if obj.topic else None))

    initial = None
    if cfg.initial_alignment == "groundtruth":
        if not truth:
            raise ValueError("initial_alignment: groundtruth needs every robot's groundtruth topic")
        initial = {}
        for r in names:
            b = truth[r].pose(stamps[0]).compose(odometry[r].pose(stamps[0]).inverse())
            initial[r] = Pose.from_gtsam(b)
    elif isinstance(cfg.initial_alignment, dict):
        initial = {r: Pose(*p) for r, p in cfg.initial_alignment.items()}
    scenario = Scenario(
        name=cfg.name or Path(bagset.paths[0]).stem,
        robots=names,
        rate_hz=rate_hz,
        object_class=cfg.object_class,
        links=cfg.links,
        landmark_class=cfg.landmark_class,
        initial_alignment=initial,
    )
    output = Path(output)
    config_source = config if isinstance(config, str | Path) else None
    with LogWriter(output, inputs=[*bagset.paths, config_source]) as writer:
        writer.write(scenario)
        for k, t_k in enumerate(stamps):
            stamp = round(t_k, 6)
            if truth:
                poses = {r: truth[r].pose(t_k) for r in names}
                writer.write(GroundTruthPoses(stamp, {r: Pose.from_gtsam(p) for r, p in poses.items()}))
                present = []
                for obj, track in objects:
                    position = np.array(obj.position, float) if track is None else track.at(t_k)
                    if position is not None:
                        present.append((obj, position))
                gt = []
                for obj, position in present:
                    # Occluders: the tracked objects (people), each but the object itself.
                    others = [p for (o, p) in present if o.class_name == cfg.object_class and o is not obj]
                    seen = _observed(cfg.visibility.get(obj.class_name), names, poses, position, others)
                    gt.append(GroundTruthObject(obj.id, obj.class_name, position, seen))
                writer.write(GroundTruthObjects(stamp, tuple(gt)))
            for r in names:
                pose = odometry[r].pose(t_k)
                cov = odometry[r].covariance(t_k)
                robot_cfg = next(x for x in cfg.robots if x.name == r)
                body = cov if robot_cfg.covariance == "child" else ros_to_body_covariance(pose.theta(), cov)
                writer.write(Odometry(r, stamp, Pose.from_gtsam(pose), body))
                writer.write(Detections(r, stamp, tuple(per_frame[r][k])))
    for topic in detection_topics:
        if not messages[topic]:
            logger.warning("detection topic %s (%s) has no messages", topic, bagset.where(topic))
    return ImportResult(
        path=output,
        bags=tuple(bagset.paths),
        robots=names,
        frames=count,
        rate_hz=rate_hz,
        start=stamps[0],
        duration=count * period,
        detections=class_counts,
        messages=dict(stats),
        groundtruth=bool(truth),
    )
