"""``export_ros2``: a replay's output log -> a ROS 2 bag (MCAP) that RViz, Foxglove and ``ros2 bag`` read, and
:func:`read_export` to read it back.

Topics (frames ``<robot>/local`` = the robot's odometry frame, ``<robot>/base_link`` = its body):

* ``/<robot>/tracks`` (``vision_msgs/Detection3DArray``, frame ``<robot>/local``): one ``Detection3D`` per
  confirmed track, ``id`` the track's id, ``results[0]`` the object class (score 1) with the position
  and its covariance (the 2 x 2 position block of the track's 4 x 4 in x, y; z fixed at 0), the box centred
  there and turned along the track's velocity;
* ``/<robot>/alignment/<neighbor>`` (``geometry_msgs/PoseWithCovarianceStamped``, frame
  ``<neighbor>/local``): ``T_i^j``, the pose of ``<robot>/local`` in ``<neighbor>/local``; its covariance
  converted from the log's right perturbation to ROS's parent-frame convention (:mod:`.convert`);
* ``/<robot>/odometry`` (``nav_msgs/Odometry``, ``<robot>/local`` -> ``<robot>/base_link``), converted alike;
* ``/tf`` (``tf2_msgs/TFMessage``), every frame: ``<robot>/local`` -> ``<robot>/base_link`` for every robot,
  and ``<root>/local`` -> ``<j>/local`` for every other robot j, from the latest estimate between the root
  robot and j (the root's own ``inv(T_root^j)``, or else j's ``T_j^root``), so one tree holds the team.

The velocity's speed and the rest of the 4 x 4 track covariance do not fit these messages and are not
exported. z, roll and pitch get zero variance.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np
from tqdm import tqdm

from motlee_graph.io import read_log

from .bag import BagSet, BagWriter, header
from .convert import (
    body_to_ros_covariance,
    planar_covariance,
    quaternion_from_yaw,
    ros_to_body_covariance,
    six_by_six,
    yaw_from_quaternion,
)

__all__ = ["ExportResult", "ExportedBag", "export_ros2", "read_export"]


@dataclass
class ExportResult:
    path: Path
    robots: tuple[str, ...]
    frames: int
    tracks: int
    alignments: int
    messages: int

    def summary(self) -> str:
        return (
            f"wrote {self.path}: {len(self.robots)} robots ({', '.join(self.robots)}), {self.frames} frames, "
            f"{self.tracks} track states, {self.alignments} alignments, {self.messages} messages"
        )


def _pose(x: float, y: float, yaw: float) -> dict:
    qx, qy, qz, qw = quaternion_from_yaw(yaw)
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def _tf(parent: str, child: str, pose: gtsam.Pose2, stamp: float) -> dict:
    qx, qy, qz, qw = quaternion_from_yaw(pose.theta())
    return {
        "header": header(stamp, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": pose.x(), "y": pose.y(), "z": 0.0},
            "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }


def export_ros2(log, output, *, tf_root: str | None = None, progress: bool = False) -> ExportResult:
    """Write the replay output ``log`` (tracks, alignments, odometry) as the ROS 2 bag ``output``."""
    data = read_log(log, groundtruth=False)
    scenario = data.scenario
    robots = scenario.robots
    root = tf_root or robots[0]
    if root not in robots:
        raise ValueError(f"--tf-root {root!r} is not a robot of {log} ({', '.join(robots)})")
    if not any(f.tracks for f in data.frames):
        raise ValueError(f"{log} has no tracks: give the output of motlee-graph replay, not its input")
    latest: dict[tuple[str, str], gtsam.Pose2] = {}
    tracks = alignments = 0
    output = Path(output)
    with BagWriter(output, inputs=[log]) as bag:
        bar = tqdm(data.frames, desc="export-ros2", unit="frame", disable=not progress or None, file=sys.stderr)
        for frame in bar:
            t = frame.stamp
            transforms = []
            for robot in robots:
                odom = frame.odometry.get(robot)
                if odom is not None:
                    cov = body_to_ros_covariance(odom.pose.theta, odom.covariance)
                    bag.write(
                        f"/{robot}/odometry",
                        "nav_msgs/Odometry",
                        {
                            "header": header(t, f"{robot}/local"),
                            "child_frame_id": f"{robot}/base_link",
                            "pose": {
                                "pose": _pose(odom.pose.x, odom.pose.y, odom.pose.theta),
                                "covariance": six_by_six(cov),
                            },
                            "twist": {"twist": {"linear": {}, "angular": {}}, "covariance": [0.0] * 36},
                        },
                        t,
                    )
                    transforms.append(_tf(f"{robot}/local", f"{robot}/base_link", odom.pose.to_gtsam(), t))
                found = frame.tracks.get(robot)
                if found is None:
                    continue
                detections = []
                for track in found.tracks:
                    x, y = (float(v) for v in track.position)
                    heading = math.atan2(track.velocity[1], track.velocity[0]) if np.any(track.velocity) else 0.0
                    cov = np.zeros((6, 6))
                    cov[:2, :2] = track.covariance[:2, :2]
                    pose = _pose(x, y, heading)
                    detections.append(
                        {
                            "header": header(t, f"{robot}/local"),
                            "results": [
                                {
                                    "hypothesis": {"class_id": scenario.object_class, "score": 1.0},
                                    "pose": {"pose": pose, "covariance": [float(v) for v in cov.reshape(-1)]},
                                }
                            ],
                            "bbox": {"center": pose, "size": {"x": 0.5, "y": 0.5, "z": 1.7}},
                            "id": track.id,
                        }
                    )
                tracks += len(detections)
                bag.write(
                    f"/{robot}/tracks",
                    "vision_msgs/Detection3DArray",
                    {"header": header(t, f"{robot}/local"), "detections": detections},
                    t,
                )
            for a in frame.alignments:
                p = a.transform
                cov = body_to_ros_covariance(p.theta, a.covariance)
                bag.write(
                    f"/{a.robot}/alignment/{a.neighbor}",
                    "geometry_msgs/PoseWithCovarianceStamped",
                    {
                        "header": header(a.stamp, f"{a.neighbor}/local"),
                        "pose": {"pose": _pose(p.x, p.y, p.theta), "covariance": six_by_six(cov)},
                    },
                    a.stamp,
                )
                latest[(a.robot, a.neighbor)] = p.to_gtsam()
                alignments += 1
            for other in robots:
                if other == root:
                    continue
                if (root, other) in latest:  # T_root^other: root/local in other/local
                    pose = latest[(root, other)].inverse()
                elif (other, root) in latest:  # T_other^root: other/local in root/local
                    pose = latest[(other, root)]
                else:
                    continue
                transforms.append(_tf(f"{root}/local", f"{other}/local", pose, t))
            bag.write("/tf", "tf2_msgs/TFMessage", {"transforms": transforms}, t)
        count = bag.message_count
    return ExportResult(output, robots, len(data.frames), tracks, alignments, count)


@dataclass
class ExportedBag:
    """What :func:`read_export` reads back: per robot, (stamp, [(id, class, position (2,), covariance
    (2, 2))]) per frame; per (robot, neighbor), (stamp, (x, y, theta), covariance (3, 3) right perturbation)
    per estimate; and the /tf transforms as (stamp, parent, child, (x, y, theta))."""

    tracks: dict = field(default_factory=dict)
    alignments: dict = field(default_factory=dict)
    transforms: list = field(default_factory=list)


def read_export(path) -> ExportedBag:
    """Read a bag written by :func:`export_ros2` back with the ROS 2 reader."""
    bags = BagSet([path])
    out = ExportedBag()
    topics = [t for t in bags.topics if t.endswith("/tracks") or "/alignment/" in t or t == "/tf"]
    messages = bags.messages(topics)
    for topic in topics:
        if topic.endswith("/tracks"):
            robot = topic.strip("/").split("/")[0]
            rows = out.tracks.setdefault(robot, [])
            for m in messages[topic]:
                frame = []
                for d in m.msg.detections:
                    r = d.results[0]
                    cov = np.asarray(list(r.pose.covariance), float).reshape(6, 6)[:2, :2]
                    p = r.pose.pose.position
                    frame.append((d.id, r.hypothesis.class_id, np.array([p.x, p.y]), cov))
                rows.append((m.stamp, frame))
        elif "/alignment/" in topic:
            robot, _, neighbor = topic.strip("/").split("/")
            rows = out.alignments.setdefault((robot, neighbor), [])
            for m in messages[topic]:
                p, q = m.msg.pose.pose.position, m.msg.pose.pose.orientation
                theta = yaw_from_quaternion(q.x, q.y, q.z, q.w)
                cov = ros_to_body_covariance(theta, planar_covariance(list(m.msg.pose.covariance)))
                rows.append((m.stamp, (p.x, p.y, theta), cov))
        else:
            for m in messages[topic]:
                for t in m.msg.transforms:
                    q = t.transform.rotation
                    out.transforms.append(
                        (
                            m.stamp,
                            t.header.frame_id,
                            t.child_frame_id,
                            (
                                t.transform.translation.x,
                                t.transform.translation.y,
                                yaw_from_quaternion(q.x, q.y, q.z, q.w),
                            ),
                        )
                    )
    return out
