"""Run a scenario and write its spec log (``docs/log-format.md``).

Per frame k (stamp ``epoch + k / rate_hz``) the log gets ``/groundtruth/poses``, ``/groundtruth/objects``
and, for every robot, ``/<robot>/odometry`` and ``/<robot>/detections``; ``/scenario`` comes first. The same
scenario and seed always give a byte-identical file.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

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

from .config import ScenarioConfig, load_scenario
from .odometry import OdometryTrack, simulate_odometry
from .pedestrians import min_separation
from .rounding import COVARIANCE_DIGITS, POSITION_DECIMALS, THETA_DECIMALS, round_covariance, round_fixed
from .sensors import SimulatedSensor
from .world import (
    STREAM_INITIAL_ALIGNMENT,
    STREAM_ODOMETRY,
    STREAM_SENSOR,
    World,
    build_world,
    initial_alignment,
    stream,
)

__all__ = [
    "Motion",
    "PairDrift",
    "SimulationResult",
    "pair_drift",
    "simulate",
    "simulate_motion",
    "simulate_seeds",
    "stamp_of",
]

logger = logging.getLogger(__name__)

PROGRESS_MIN_FRAMES = 600
"""Runs with at least this many frames show a progress bar (when asked to)."""


def stamp_of(config: ScenarioConfig, frame: int) -> float:
    """Unix stamp [s] of ``frame``, rounded to the microsecond so it is written short."""
    return round(config.epoch + frame / config.rate_hz, 6)


@dataclass(frozen=True)
class PairDrift:
    """True misalignment of robot pair (i, j) at the last frame relative to the first:
    ``xi = Log(inv(T_i^j(k0)) * T_i^j(K))`` with ``T_i^j = inv(W_T_Lj) * W_T_Li``; ``translation`` [m] is
    ``|xi_xy|``, ``heading_deg`` is ``|xi_theta|`` in degrees."""

    robot: str
    neighbor: str
    translation: float
    heading_deg: float


@dataclass(frozen=True)
class SimulationResult:
    """Summary of one simulation run.

    Counts are totals over robots and frames: ``observations`` are (robot, object, frame) triples in which a
    sensor saw an object; ``missed`` of those were not reported although the class's detector ran in that
    frame; ``false_alarms`` are reported detections of
    nothing. ``covisible_fraction`` is the fraction of (pedestrian, frame) pairs seen by at least two robots.
    ``drift`` has one entry per unordered robot pair. ``pedestrian_separation`` [m] is the smallest distance
    between two pedestrians in any frame (``inf`` with fewer than two).
    """

    path: Path
    scenario: str
    seed: int
    frames: int
    duration: float
    robots: tuple[str, ...]
    pedestrians: int
    cones: int
    pedestrian_source: str
    messages: int
    file_bytes: int
    detections: int
    person_detections: int
    cone_detections: int
    false_alarms: int
    observations: int
    missed: int
    covisible_fraction: float
    odometry_final_error: Mapping[str, tuple[float, float]] = field(repr=False)
    drift: tuple[PairDrift, ...] = field(repr=False)
    pedestrian_separation: float = math.inf

    def __post_init__(self):
        object.__setattr__(self, "odometry_final_error", MappingProxyType(dict(self.odometry_final_error)))

    def summary(self) -> str:
        """One human-readable paragraph."""
        lines = [
            f"{self.path}: scenario {self.scenario!r}, seed {self.seed}, {self.frames} frames ({self.duration:.1f} s), "
            f"{len(self.robots)} robots, {self.pedestrians} pedestrians ({self.pedestrian_source}), "
            f"{self.cones} cones, {self.messages} messages, {self.file_bytes / 1024:.0f} KiB",
            f"detections {self.detections} (person {self.person_detections} incl. {self.false_alarms} false alarms, "
            f"cone {self.cone_detections}); observed {self.observations}, missed {self.missed}; "
            f"pedestrians co-visible {100 * self.covisible_fraction:.0f} % of the time"
            + (f", at least {self.pedestrian_separation:.2f} m apart" if self.pedestrians > 1 else ""),
        ]
        if self.drift:
            pairs = ", ".join(
                f"{d.robot}-{d.neighbor} {d.translation:.2f} m/{d.heading_deg:.1f} deg" for d in self.drift
            )
            lines.append(f"final frame misalignment: {pairs}")
        return "\n".join(lines)


def _pose(values: np.ndarray) -> Pose:
    return Pose(float(values[0]), float(values[1]), float(values[2]))


def _written_odometry(track: OdometryTrack) -> tuple[np.ndarray, np.ndarray]:
    poses = np.empty_like(track.poses)
    poses[:, :2] = round_fixed(track.poses[:, :2], POSITION_DECIMALS)
    poses[:, 2] = round_fixed(track.poses[:, 2], THETA_DECIMALS)
    covariances = np.stack([round_covariance(c, COVARIANCE_DIGITS) for c in track.covariances])
    return poses, covariances


def pair_drift(
    names: tuple[str, ...], truth: np.ndarray, odometry: np.ndarray, frame: int = -1
) -> tuple[PairDrift, ...]:
    """True misalignment of every robot pair at ``frame`` relative to frame 0 (see :class:`PairDrift`).

    ``truth`` and ``odometry`` are (R, N, 3) ``T_world_body`` and ``T_local_body`` per robot and frame.
    """

    def world_from_local(i: int, k: int) -> gtsam.Pose2:
        return gtsam.Pose2(*truth[i, k]).compose(gtsam.Pose2(*odometry[i][k]).inverse())

    out = []
    last = frame % truth.shape[1]
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            start = world_from_local(j, 0).between(world_from_local(i, 0))
            end = world_from_local(j, last).between(world_from_local(i, last))
            xi = gtsam.Pose2.Logmap(start.between(end))
            out.append(PairDrift(names[i], names[j], float(np.hypot(xi[0], xi[1])), math.degrees(abs(xi[2]))))
    return tuple(out)


@dataclass(frozen=True)
class Motion:
    """The truth and the written (rounded) odometry of a run, without sensors or a log.

    ``odometry_poses`` (R, N, 3) ``T_local_body``; ``odometry_covariances`` (R, N, 3, 3); ``biases`` the
    drawn gyro biases [rad/s]; ``drift`` the pairs' misalignment at the last frame.
    """

    config: ScenarioConfig = field(repr=False)
    world: World = field(repr=False)
    odometry_poses: np.ndarray = field(repr=False)
    odometry_covariances: np.ndarray = field(repr=False)
    biases: tuple[float, ...]
    drift: tuple[PairDrift, ...]


def _prepare(
    config: ScenarioConfig | str | Path | Mapping[str, Any],
    seed: int,
    init_error_t: float | None,
    duration: float | None,
    init_error_sample: int | None = None,
) -> tuple[ScenarioConfig, int]:
    config = load_scenario(config)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if init_error_t is not None:
        config = replace(config, initial_alignment=replace(config.initial_alignment, error_t=float(init_error_t)))
    if init_error_sample is not None:
        config = replace(config, initial_alignment=replace(config.initial_alignment, sample=int(init_error_sample)))
    if duration is not None:
        config = replace(config, duration=float(duration))
    return config, int(seed)


def simulate_motion(
    config: ScenarioConfig | str | Path | Mapping[str, Any], seed: int, *, duration: float | None = None
) -> Motion:
    """The robots' truth and odometry exactly as :func:`simulate` writes them, but fast (no sensors, no log).

    Useful to study or tune the drift of a scenario over many seeds.
    """
    config, seed = _prepare(config, seed, None, duration)
    world = build_world(config, seed)
    dt = 1.0 / config.rate_hz
    tracks = [
        simulate_odometry(config.robot_odometry(i), world.robot_poses[i], dt, stream(seed, STREAM_ODOMETRY, i))
        for i in range(len(config.robots))
    ]
    written = [_written_odometry(track) for track in tracks]
    poses = np.stack([w[0] for w in written])
    covariances = np.stack([w[1] for w in written])
    return Motion(
        config=config,
        world=world,
        odometry_poses=poses,
        odometry_covariances=covariances,
        biases=tuple(t.bias for t in tracks),
        drift=pair_drift(config.robot_names, world.robot_poses, poses),
    )


def _scenario_message(config: ScenarioConfig, world: World, seed: int) -> Scenario:
    names = config.robot_names
    alignment = None
    if config.initial_alignment.publish:
        beliefs = initial_alignment(
            config.initial_alignment,
            world.robot_poses[:, 0, :],
            stream(seed, STREAM_INITIAL_ALIGNMENT, config.initial_alignment.sample),
        )
        alignment = {}
        for name, belief in zip(names, beliefs, strict=True):
            x, y = round_fixed([belief.x(), belief.y()], POSITION_DECIMALS)
            theta = round_fixed(belief.theta(), THETA_DECIMALS)
            alignment[name] = Pose(float(x), float(y), float(theta))
    return Scenario(
        name=config.name,
        robots=names,
        rate_hz=float(config.rate_hz),
        object_class="person",
        links=None if config.links is None else tuple((a, b) for a, b in config.links),
        landmark_class="cone" if len(world.cones) else None,
        initial_alignment=alignment,
    )


def simulate(
    config: ScenarioConfig | str | Path | Mapping[str, Any],
    seed: int,
    out_path: str | Path,
    *,
    init_error_t: float | None = None,
    init_error_sample: int | None = None,
    duration: float | None = None,
    progress: bool = False,
    validate: bool = True,
    message_index: bool = True,
) -> SimulationResult:
    """Simulate a scenario and write its log to ``out_path``.

    Args:
        config: a :class:`ScenarioConfig`, a preset name (``mobile``, ``static``), a YAML path or a mapping.
        seed: non-negative integer; the same seed gives a byte-identical log.
        out_path: the MCAP file to write.
        init_error_t: overrides ``initial_alignment.error_t`` [m] (the paper's initial-alignment error).
        init_error_sample: overrides ``initial_alignment.sample``, which draw of that error (the rest of the log
            does not change).
        duration: overrides the scenario's duration [s].
        progress: show a tqdm progress bar on stderr for long runs.
        validate: have the writer check every message as a reader would (about half the run time).
        message_index: write MCAP message-index records (``False`` saves about 16 bytes per message; see
            :class:`~motlee_graph.io.LogWriter`).
    """
    original = config
    config, seed = _prepare(config, seed, init_error_t, duration, init_error_sample)
    motion = simulate_motion(config, seed)
    world = motion.world
    names = config.robot_names
    sensors = [
        SimulatedSensor(config.robot_sensor(i), config.pedestrians.radius, stream(seed, STREAM_SENSOR, i))
        for i in range(len(names))
    ]
    people_ids = [f"p{i}" for i in range(world.people.shape[0])]
    cone_ids = [f"c{i}" for i in range(len(world.cones))]
    counts = dict.fromkeys(("person", "cone", "false", "observations", "missed", "covisible"), 0)

    out_path = Path(out_path)
    frames = config.frame_count
    show = progress and frames >= PROGRESS_MIN_FRAMES
    source = original if isinstance(original, str | Path) and Path(original).is_file() else None
    with LogWriter(out_path, validate=validate, message_index=message_index, inputs=[source]) as writer:
        writer.write(_scenario_message(config, world, seed))
        bar = tqdm(
            range(frames), desc=f"simulate {config.name}", unit="frame", disable=None if show else True, file=sys.stderr
        )
        for k in bar:
            stamp = stamp_of(config, k)
            people = world.people[:, k, :]
            frames_seen = [s.observe(world.robot_poses[i, k], people, world.cones, k) for i, s in enumerate(sensors)]
            writer.write(
                GroundTruthPoses(stamp, {name: _pose(world.robot_poses[i, k]) for i, name in enumerate(names)})
            )
            objects = []
            for p, pid in enumerate(people_ids):
                seen_by = tuple(names[i] for i, f in enumerate(frames_seen) if f.people_seen[p])
                counts["covisible"] += len(seen_by) >= 2
                objects.append(GroundTruthObject(pid, "person", people[p], seen_by))
            for c, cid in enumerate(cone_ids):
                seen_by = tuple(names[i] for i, f in enumerate(frames_seen) if f.cones_seen[c])
                objects.append(GroundTruthObject(cid, "cone", world.cones[c], seen_by))
            writer.write(GroundTruthObjects(stamp, tuple(objects)))
            for i, name in enumerate(names):
                odometry_pose = _pose(motion.odometry_poses[i, k])
                writer.write(Odometry(name, stamp, odometry_pose, motion.odometry_covariances[i, k]))
                sensed = frames_seen[i]
                detections = tuple(Detection(d.class_name, d.position, d.covariance) for d in sensed.detections)
                writer.write(Detections(name, stamp, detections))
                counts["observations"] += int(sensed.people_seen.sum() + sensed.cones_seen.sum())
                counts["missed"] += sensed.missed
                counts["false"] += sum(1 for d in sensed.detections if d.source < 0)
                counts["person"] += sum(1 for d in sensed.detections if d.class_name == "person")
                counts["cone"] += sum(1 for d in sensed.detections if d.class_name == "cone")
        message_count = writer.message_count

    final_errors = {}
    for i, name in enumerate(names):
        truth_local = gtsam.Pose2(*world.robot_poses[i, 0]).between(gtsam.Pose2(*world.robot_poses[i, -1]))
        error = gtsam.Pose2.Logmap(gtsam.Pose2(*motion.odometry_poses[i, -1]).between(truth_local))
        final_errors[name] = (float(np.hypot(error[0], error[1])), math.degrees(abs(error[2])))
    person_frames = world.people.shape[0] * frames
    result = SimulationResult(
        path=out_path,
        scenario=config.name,
        seed=seed,
        frames=frames,
        duration=frames / config.rate_hz,
        robots=names,
        pedestrians=world.people.shape[0],
        cones=len(world.cones),
        pedestrian_source=world.pedestrian_source,
        messages=message_count,
        file_bytes=out_path.stat().st_size,
        detections=counts["person"] + counts["cone"],
        person_detections=counts["person"],
        cone_detections=counts["cone"],
        false_alarms=counts["false"],
        observations=counts["observations"],
        missed=counts["missed"],
        covisible_fraction=counts["covisible"] / person_frames if person_frames else 0.0,
        odometry_final_error=final_errors,
        drift=motion.drift,
        pedestrian_separation=min_separation(world.people),
    )
    logger.info("%s", result.summary())
    return result


def simulate_seeds(
    preset: str,
    seeds: int,
    directory: str | Path,
    *,
    duration: float | None = None,
    first: int = 0,
    reuse: bool = False,
) -> list[Path]:
    """Logs of ``preset`` for seeds ``first`` .. ``first + seeds - 1``, written to
    ``directory/<preset>_<seed>.mcap`` (unvalidated: the simulator's own output), e.g. for experiments over
    several recordings. With ``reuse``, a log already there under that name is kept, not simulated again
    (the simulator is deterministic in the seed, so only a log of another ``duration`` would differ)."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    if first < 0:
        raise ValueError(f"first must be >= 0, got {first}")
    paths = []
    for seed in range(first, first + seeds):
        path = Path(directory) / f"{preset}_{seed}.mcap"
        if not (reuse and path.exists()):
            simulate(preset, seed, path, duration=duration, validate=False)
        paths.append(path)
    return paths
