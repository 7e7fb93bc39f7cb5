"""A ROS 2 team bag rendered from a simulated log: what a real team would record, for tests and the worked
example of ``docs/ros2.md``.

From a log of ``motlee-graph simulate`` (its odometry, ground truth and the scenario's sensor settings), per
robot:

* ``/<r>/odom`` (``nav_msgs/Odometry``, frame ``<r>/odom`` -> ``<r>/base_link``) at ``odometry_rate_hz``
  (50 Hz), each robot on its own clock phase: the log's odometry interpolated on SE(2), its covariance in
  ROS's parent-frame convention (6 x 6, with large variances on z, roll and pitch, which the import drops);
* ``/<r>/camera/detections`` (``vision_msgs/Detection2DArray``) at the frame rate with a fixed offset per
  robot and jitter: the log's own person detections (so the same misses and false alarms), each matched to
  the person it saw and rendered where that person is at the camera's own stamp, through a fisheye
  (equidistant, T265-like) camera with ``pixel_std`` of pixel noise on the box's bottom centre (the log's
  false alarms stay where the log put them); ``/<r>/camera/camera_info`` (``sensor_msgs/CameraInfo``) at 1 Hz;
* ``/<r>/lidar/points`` (``sensor_msgs/PointCloud2``) at ``lidar_rate_hz``: a ray-cast scan of the cones, the
  people (cylinders) and the ground, with range noise and outliers;
* ``/mocap/<r>/pose`` and ``/mocap/<person>/pose`` (``geometry_msgs/PoseStamped``, frame ``world``) at
  ``mocap_rate_hz``; the cones are surveyed (fixed positions in the import config);
* ``/tf_static``: each robot's camera and lidar mounts.

:func:`write_team_bag` writes the bag and the import config (YAML) that maps it; ``python -m
frontends.ros2.synthetic LOG BAG CONFIG`` does the same from the command line.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np
import yaml

from motlee_graph.io import read_log
from motlee_graph.outputs import check_outputs, write_text

from .bag import BagWriter, header
from .convert import body_to_ros_covariance, interpolate_pose, quaternion_from_yaw, six_by_six

__all__ = ["Rig", "SyntheticBag", "write_team_bag"]

T265_K = ((286.0, 0.0, 424.0), (0.0, 286.0, 400.0), (0.0, 0.0, 1.0))
T265_D = (-0.0077, 0.0440, -0.0410, 0.0075)  # equidistant k1..k4, typical of a T265 fisheye
T265_SIZE = (848, 800)


@dataclass(frozen=True)
class Rig:
    """The sensors and clocks of the rendered robots."""

    odometry_rate_hz: float = 50.0
    mocap_rate_hz: float = 20.0
    lidar_rate_hz: float = 2.0
    camera_height: float = 1.2
    camera_pitch_down_deg: float = 5.0
    pixel_std: float = 3.0  # [px] on the box's bottom centre (a person detector's box is not exact)
    person_height: float = 1.7
    person_radius: float = 0.2
    match_gate: float = 1.0  # [m] a log detection this close to a person is that person's
    camera_offsets: tuple[float, ...] = (0.012, -0.021, 0.027, -0.008, 0.018, -0.015)  # [s] per robot
    camera_jitter: float = 0.002  # [s]
    lidar_height: float = 0.5
    lidar_pitch_down_deg: float = 5.0
    lidar_pattern: dict = field(default_factory=dict)  # ScanPattern overrides
    cone_height: float = 0.45
    cone_base_radius: float = 0.15


@dataclass(frozen=True)
class SyntheticBag:
    bag: Path
    config: Path
    messages: int
    clouds: int
    boxes: int


def _interp_index(stamps: np.ndarray, t: float) -> tuple[int, float] | None:
    if t < stamps[0] or t > stamps[-1]:
        return None
    i = min(int(np.searchsorted(stamps, t, side="right")) - 1, len(stamps) - 2)
    return i, (t - stamps[i]) / (stamps[i + 1] - stamps[i])


def _pose_msg(x, y, theta, z=0.0):
    qx, qy, qz, qw = quaternion_from_yaw(theta)
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def _transform(parent: str, child: str, matrix: np.ndarray, stamp: float) -> dict:
    from scipy.spatial.transform import Rotation

    qx, qy, qz, qw = Rotation.from_matrix(matrix[:3, :3]).as_quat()
    t = matrix[:3, 3]
    return {
        "header": header(stamp, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": t[0], "y": t[1], "z": t[2]},
            "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }


def _lidar_mount(height: float, yaw: float, pitch_down: float) -> np.ndarray:
    from frontends.camera.ground import _rot_y, _rot_z

    out = np.eye(4)
    out[:3, :3] = _rot_z(yaw) @ _rot_y(pitch_down)
    out[:3, 3] = (0.1 * math.cos(yaw), 0.1 * math.sin(yaw), height)
    return out


def write_team_bag(
    log_path: str | Path,
    bag_path: str | Path,
    config_path: str | Path,
    *,
    scenario: str = "mobile",
    seed: int = 0,
    rig: Rig = Rig(),
) -> SyntheticBag:
    """Render the simulated log ``log_path`` (of the simulator preset or scenario file ``scenario``) as the
    ROS 2 team bag ``bag_path``, and write the import config ``config_path`` that maps it."""
    from frontends.camera import CameraModel, optical_mount
    from frontends.pointcloud import ScanPattern, cloud_message, render_scan
    from frontends.pointcloud.render import sensor_pose
    from frontends.simulator import load_scenario

    check_outputs([bag_path, config_path], [log_path])
    sim = load_scenario(scenario)
    log = read_log(log_path)
    if not log.has_groundtruth:
        raise ValueError(f"{log_path}: the log has no ground truth to render")
    robots = log.scenario.robots
    rng = np.random.default_rng(seed)
    frames = log.frames
    stamps = np.array([f.stamp for f in frames])
    period = 1.0 / log.scenario.rate_hz
    people_ids = sorted(
        {o.id for f in frames for o in f.groundtruth_objects.objects if o.class_name == log.scenario.object_class}
    )
    cones = {
        o.id: np.array(o.position)
        for o in frames[0].groundtruth_objects.objects
        if o.class_name == (log.scenario.landmark_class or "cone")
    }
    cone_xy = np.array(list(cones.values())).reshape(-1, 2)

    def people_at(t: float) -> dict[str, np.ndarray]:
        where = _interp_index(stamps, t)
        if where is None:
            return {}
        i, a = where
        out = {}
        before = {o.id: o.position for o in frames[i].groundtruth_objects.objects}
        after = {o.id: o.position for o in frames[i + 1].groundtruth_objects.objects}
        for pid in people_ids:
            if pid in before and pid in after:
                out[pid] = (1 - a) * np.asarray(before[pid]) + a * np.asarray(after[pid])
        return out

    def truth_at(robot: str, t: float) -> gtsam.Pose2 | None:
        where = _interp_index(stamps, t)
        if where is None:
            return None
        i, a = where
        return interpolate_pose(
            frames[i].groundtruth_poses.poses[robot].to_gtsam(),
            frames[i + 1].groundtruth_poses.poses[robot].to_gtsam(),
            a,
        )

    messages: list[tuple[float, str, str, dict]] = []
    boxes = clouds = 0
    pattern = ScanPattern(**rig.lidar_pattern)
    camera_models, lidar_mounts, offsets = {}, {}, {}
    transforms = []
    for i, robot in enumerate(robots):
        sensor = sim.robot_sensor(i)
        yaw = math.radians(sensor.heading_offset_deg)
        mount = optical_mount(
            0.1 * math.cos(yaw), 0.1 * math.sin(yaw), rig.camera_height, yaw, math.radians(rig.camera_pitch_down_deg)
        )
        camera_models[robot] = CameraModel.fisheye(T265_K, T265_D, *T265_SIZE, mount, f"{robot}/camera_optical")
        lidar_mounts[robot] = _lidar_mount(rig.lidar_height, yaw, math.radians(rig.lidar_pitch_down_deg))
        transforms.append(_transform(f"{robot}/base_link", f"{robot}/camera_optical", mount, stamps[0]))
        transforms.append(_transform(f"{robot}/base_link", f"{robot}/lidar", lidar_mounts[robot], stamps[0]))
        offsets[robot] = rig.camera_offsets[i % len(rig.camera_offsets)]
    messages.append((stamps[0], "/tf_static", "tf2_msgs/TFMessage", {"transforms": transforms}))

    for i, robot in enumerate(robots):
        odom_poses = [f.odometry[robot].pose.to_gtsam() for f in frames]
        odom_covs = [body_to_ros_covariance(f.odometry[robot].pose.theta, f.odometry[robot].covariance) for f in frames]
        # Odometry at its own rate and phase.
        step = 1.0 / rig.odometry_rate_hz
        t = stamps[0] + (0.0037 * (i + 1)) % step
        while t <= stamps[-1]:
            j, a = _interp_index(stamps, t)
            pose = interpolate_pose(odom_poses[j], odom_poses[j + 1], a)
            cov = (1 - a) * odom_covs[j] + a * odom_covs[j + 1]
            msg = {
                "header": header(t, f"{robot}/odom"),
                "child_frame_id": f"{robot}/base_link",
                "pose": {"pose": _pose_msg(pose.x(), pose.y(), pose.theta()), "covariance": six_by_six(cov, 1e3)},
                "twist": {"twist": {"linear": {}, "angular": {}}, "covariance": [0.0] * 36},
            }
            messages.append((t, f"/{robot}/odom", "nav_msgs/Odometry", msg))
            t += step
        # Motion capture.
        step = 1.0 / rig.mocap_rate_hz
        t = stamps[0] + (0.0011 * (i + 1)) % step
        while t <= stamps[-1]:
            p = truth_at(robot, t)
            messages.append(
                (
                    t,
                    f"/mocap/{robot}/pose",
                    "geometry_msgs/PoseStamped",
                    {"header": header(t, "world"), "pose": _pose_msg(p.x(), p.y(), p.theta())},
                )
            )
            t += step
        # Camera info at 1 Hz.
        model = camera_models[robot]
        k = [float(v) for row in T265_K for v in row]
        info = {
            "height": T265_SIZE[1],
            "width": T265_SIZE[0],
            "distortion_model": "equidistant",
            "d": list(T265_D),
            "k": k,
            "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": [*k[:3], 0.0, *k[3:6], 0.0, *k[6:], 0.0],
        }
        t = stamps[0]
        while t <= stamps[-1]:
            messages.append(
                (
                    t,
                    f"/{robot}/camera/camera_info",
                    "sensor_msgs/CameraInfo",
                    {"header": header(t, f"{robot}/camera_optical"), **info},
                )
            )
            t += 1.0
        # Person boxes at the frame rate, on the camera's clock.
        for frame in frames:
            t = frame.stamp + offsets[robot] + rng.normal(0.0, rig.camera_jitter)
            pose = truth_at(robot, t)
            if pose is None:
                continue
            # The log's own detection events: each person detection is matched to the person it saw (the
            # nearest, within a gate, one to one) and rendered where that person is at the camera's stamp;
            # the rest are the log's false alarms, rendered where the log put them.
            truth_k = frame.groundtruth_poses.poses[robot].to_gtsam()
            people_k = {
                o.id: np.asarray(truth_k.transformTo(gtsam.Point2(*o.position)))
                for o in frame.groundtruth_objects.objects
                if o.class_name == log.scenario.object_class
            }
            sensed = [
                np.asarray(d.position)
                for d in frame.detections[robot].detections
                if d.class_name == log.scenario.object_class
            ]
            pairs = sorted(
                (float(np.hypot(*(d - p))), n, pid) for n, d in enumerate(sensed) for pid, p in people_k.items()
            )
            matched: dict[int, str] = {}
            for distance, n, pid in pairs:
                if distance <= rig.match_gate and n not in matched and pid not in matched.values():
                    matched[n] = pid
            positions = people_at(t)
            detections = []
            feet = []
            for n, d in enumerate(sensed):
                pid = matched.get(n)
                if pid is not None and pid in positions:
                    feet.append(np.asarray(pose.transformTo(gtsam.Point2(*positions[pid]))))
                else:
                    feet.append(d)
            for foot in feet:
                pts = np.array([[foot[0], foot[1], 0.0], [foot[0], foot[1], rig.person_height]])
                pixels, ok = model.project(pts)
                if not ok[0]:
                    continue
                bottom = pixels[0] + rng.normal(0.0, rig.pixel_std, 2)
                height = max(abs(pixels[0, 1] - pixels[1, 1]), 4.0) if ok[1] else 200.0
                detections.append(
                    {
                        "header": header(t, f"{robot}/camera_optical"),
                        "results": [
                            {
                                "hypothesis": {"class_id": "person", "score": 0.9},
                                "pose": {"pose": _pose_msg(0.0, 0.0, 0.0), "covariance": [0.0] * 36},
                            }
                        ],
                        "bbox": {
                            "center": {"position": {"x": bottom[0], "y": bottom[1] - height / 2}, "theta": 0.0},
                            "size_x": 0.4 * height,
                            "size_y": height,
                        },
                        "id": "",
                    }
                )
            boxes += len(detections)
            messages.append(
                (
                    t,
                    f"/{robot}/camera/detections",
                    "vision_msgs/Detection2DArray",
                    {"header": header(t, f"{robot}/camera_optical"), "detections": detections},
                )
            )
        # Lidar scans.
        every = max(1, round(log.scenario.rate_hz / rig.lidar_rate_hz))
        for k_frame in range(i % every, len(frames), every):
            t = frames[k_frame].stamp - 0.5 * offsets[robot]
            pose = truth_at(robot, t)
            if pose is None:
                continue
            people = np.array(list(people_at(t).values())).reshape(-1, 2)
            points, _ = render_scan(
                sensor_pose((pose.x(), pose.y(), pose.theta()), lidar_mounts[robot]),
                pattern,
                rng,
                cones=cone_xy,
                cone_height=rig.cone_height,
                cone_base_radius=rig.cone_base_radius,
                cylinders=people,
                cylinder_radius=rig.person_radius,
                cylinder_height=rig.person_height,
            )
            clouds += 1
            messages.append(
                (
                    t,
                    f"/{robot}/lidar/points",
                    "sensor_msgs/PointCloud2",
                    cloud_message(points, header(t, f"{robot}/lidar")),
                )
            )
    for n, pid in enumerate(people_ids):
        step = 1.0 / rig.mocap_rate_hz
        t = stamps[0] + (0.0023 * (n + 1)) % step
        while t <= stamps[-1]:
            p = people_at(t).get(pid)
            if p is not None:
                messages.append(
                    (
                        t,
                        f"/mocap/{pid}/pose",
                        "geometry_msgs/PoseStamped",
                        {"header": header(t, "world"), "pose": _pose_msg(p[0], p[1], 0.0, 1.0)},
                    )
                )
            t += step

    messages.sort(key=lambda m: m[0])
    bag_path = Path(bag_path)
    with BagWriter(bag_path, inputs=[log_path]) as writer:
        for t, topic, kind, msg in messages:
            writer.write(topic, kind, msg, t)
        count = writer.message_count

    person = sim.robot_sensor(0).person
    cone = sim.robot_sensor(0).cone
    headings = {r: float(sim.robot_sensor(i).heading_offset_deg) for i, r in enumerate(robots)}
    config = {
        "name": f"{log.scenario.name}-ros2",
        "rate_hz": log.scenario.rate_hz,
        "tolerance": 0.4 * period,
        "object_class": log.scenario.object_class,
        "landmark_class": log.scenario.landmark_class,
        "links": None if log.scenario.links is None else [list(x) for x in log.scenario.links],
        "initial_alignment": None
        if log.scenario.initial_alignment is None
        else {r: [p.x, p.y, p.theta] for r, p in log.scenario.initial_alignment.items()},
        "robots": {
            r: {
                "odometry": f"/{r}/odom",
                "groundtruth": f"/mocap/{r}/pose",
                "detections": [
                    {
                        "topic": f"/{r}/camera/detections",
                        "camera_info": f"/{r}/camera/camera_info",
                        "pixel_std": rig.pixel_std,
                        "classes": {"person": log.scenario.object_class},
                    },
                    {
                        "topic": f"/{r}/lidar/points",
                        "class": log.scenario.landmark_class or "cone",
                        "cones": {
                            "height": rig.cone_height,
                            "base_radius": rig.cone_base_radius,
                            "max_range": min(8.0, pattern.max_range),
                        },
                    },
                ],
            }
            for r in robots
        },
        "groundtruth": {
            "objects": [
                {"id": pid, "class": log.scenario.object_class, "topic": f"/mocap/{pid}/pose"} for pid in people_ids
            ]
            + [
                {"id": cid, "class": log.scenario.landmark_class or "cone", "position": [float(v) for v in xy]}
                for cid, xy in cones.items()
            ],
            "visibility": {
                log.scenario.object_class: {
                    "min_range": person.min_range,
                    "max_range": person.max_range,
                    "fov_half_angle_deg": person.fov_half_angle_deg,
                    "heading_offset_deg": headings,
                    "occlusion_radius": sim.pedestrians.radius if person.occluded_by_people else None,
                },
                (log.scenario.landmark_class or "cone"): {
                    "min_range": cone.min_range,
                    "max_range": cone.max_range,
                    "fov_half_angle_deg": cone.fov_half_angle_deg,
                    "heading_offset_deg": headings,
                },
            },
        },
    }
    config_path = write_text(
        config_path,
        "# Import config of a synthetic team bag (frontends/ros2/synthetic.py); see docs/ros2.md for every key.\n"
        + yaml.safe_dump(config, sort_keys=False, default_flow_style=None, width=110),
        inputs=[log_path, bag_path],
    )
    return SyntheticBag(bag_path, config_path, count, clouds, boxes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m frontends.ros2.synthetic",
        description="Render a simulated log (motlee-graph simulate) as a ROS 2 team bag and write its import config.",
    )
    parser.add_argument("log", help="a simulated log (LOG.mcap)")
    parser.add_argument("bag", help="the ROS 2 bag to write (BAG.mcap)")
    parser.add_argument("config", help="the import config to write (CONFIG.yaml)")
    parser.add_argument("--scenario", default="mobile", help="the log's scenario preset or YAML file (default mobile)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the rendering (default 0)")
    args = parser.parse_args(argv)
    result = write_team_bag(args.log, args.bag, args.config, scenario=args.scenario, seed=args.seed)
    print(
        f"wrote {result.bag} ({result.messages} messages: {result.boxes} person boxes, {result.clouds} clouds) "
        f"and {result.config}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
