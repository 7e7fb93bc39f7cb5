"""Turn a UTIAS MRCLAM dataset directory into a spec log (``docs/log-format.md``, version 1).

Window. Frame k has the stamp ``t_k = t_0 + k / rate`` (rounded to the microsecond), ``t_0 = common start +
start``, where the common start is the first time at which every robot has both ground truth and odometry
(dataset 6: 1248444191.043, 16 s after the Vicon log starts). ``duration`` gives ``round(duration * rate)``
frames; without it the window runs to the common end (the last time every robot still has data; dataset 6:
robot 1's ground truth ends 756 s after the common start). A window that runs past a robot's data is
handled by ``config.on_data_end``: ``drop`` leaves such robots out of the scenario (they remain ground-truth
objects while their Vicon track lasts), ``stop`` shortens the window to the common end.

Per frame the log gets ``/groundtruth/poses``, ``/groundtruth/objects``, then for each robot
``/<robot>/odometry`` and ``/<robot>/detections``; ``/scenario`` comes first. Names: robot subject N is
``rN`` (``r1``..``r5``), landmark subject N is ``lN`` (``l6``..``l20``).

* Odometry: dead reckoning of the velocity commands from ``t_0`` (identity there), with the first-order
  covariance of ``odometry.py`` (rates in ``config.odometry``).
* Detections: every sighting of a known barcode becomes a body-frame point with the covariance of
  ``sensing.py``; class ``robot`` for subjects 1-5, ``cone`` for landmarks. Barcodes are dropped. Each
  sighting goes to the frame nearest its time (so it is at most half a frame period, 50 ms at 10 Hz, from
  its stamp) and, with ``config.motion_correction``, is moved from the robot's pose at its own time to the
  robot's pose at the frame stamp by the robot's own dead reckoning: ``p_k = inv(T(t_k)) T(t_s) p_s``,
  ``C_k = R C R^T`` (the increment's own uncertainty over at most 50 ms is neglected). What remains is the
  observed object's motion during that time: at most 0.086 m/s (the robots' top speed) x 50 ms = 4.3 mm.
  When one frame gets two sightings of the same subject (the few images whose sightings carry stamps 1 ms
  apart), only the one nearest the stamp is kept. Dropped (and counted): sightings of barcodes missing
  from ``Barcodes.dat``, sightings of the observer's own barcode, and sightings of a robot whose ground
  truth does not cover their time (they could not be scored).
* Ground truth: Vicon poses interpolated to the stamps (``truth.py``); every robot with ground truth at the
  stamp (class ``robot``, id ``rN``) and every landmark (class ``cone``, id ``lN``) as objects, with
  ``observed_by`` from the camera model of ``config.camera`` (the observer itself excluded).
* Scenario: ``object_class: robot``, ``landmark_class: cone``, ``links: null``, ``initial_alignment`` each
  robot's true pose at ``t_0`` (``B_i = T_world_body_i(t_0)``: the local frames start at the robots' poses).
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

from motlee_graph.geometry import angle_wrap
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

from .config import MrclamConfig, load_config
from .dataset import Dataset, RobotRecords, load_dataset
from .odometry import covariance_basis, dead_reckon, odometry_covariances, relative_poses
from .sensing import in_field_of_view, range_bearing_covariance, range_bearing_to_point
from .truth import GroundTruthTrack, subject_positions

__all__ = [
    "LANDMARK_CLASS",
    "OBJECT_CLASS",
    "ImportResult",
    "import_mrclam",
    "landmark_name",
    "robot_name",
    "subject_class",
]

logger = logging.getLogger(__name__)

OBJECT_CLASS = "robot"
LANDMARK_CLASS = "cone"


def robot_name(subject: int) -> str:
    return f"r{subject}"


def landmark_name(subject: int) -> str:
    return f"l{subject}"


def subject_class(subject: int) -> str:
    """``robot`` for subjects 1-5, ``cone`` for the landmarks."""
    return OBJECT_CLASS if subject <= 5 else LANDMARK_CLASS


@dataclass(frozen=True)
class ImportResult:
    """Summary of one import.

    ``start`` [s] is the window's offset from the common start, ``start_stamp`` the first frame's Unix stamp,
    ``duration`` [s] the window length (``frames / rate_hz``). ``dropped_robots`` maps robots left out of the
    scenario to the time [s after the common start] at which their data ends. Detection counts are totals
    over robots and frames; ``unknown_barcodes`` counts the sightings of barcodes missing from ``Barcodes.dat``
    (or of the observer's own), ``without_groundtruth`` those of a robot whose Vicon track does not cover
    their time, ``merged_duplicates`` the second sightings of a subject in one frame. ``max_time_offset``
    [s] is the largest |sighting time - frame stamp| and ``max_motion_correction`` [m] the largest shift the
    motion correction applied. ``odometry_final_error`` gives per robot the dead reckoning's (translation
    [m], heading [deg], NEES) error at the last frame.
    """

    path: Path
    directory: Path
    scenario: str
    robots: tuple[str, ...]
    dropped_robots: Mapping[str, float]
    start: float
    start_stamp: float
    duration: float
    rate_hz: float
    frames: int
    messages: int
    file_bytes: int
    detections: int
    robot_detections: int
    cone_detections: int
    merged_duplicates: int
    unknown_barcodes: int
    without_groundtruth: int
    max_time_offset: float
    max_motion_correction: float
    odometry_final_error: Mapping[str, tuple[float, float, float]] = field(repr=False)

    def __post_init__(self):
        object.__setattr__(self, "dropped_robots", MappingProxyType(dict(self.dropped_robots)))
        object.__setattr__(self, "odometry_final_error", MappingProxyType(dict(self.odometry_final_error)))

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [
            f"{self.path}: {self.scenario}, {self.frames} frames at {self.rate_hz:g} Hz ({self.duration:.1f} s from "
            f"{self.start:g} s after the common start), robots {', '.join(self.robots)}, {self.messages} messages, "
            f"{self.file_bytes / 1024:.0f} KiB",
            f"detections {self.detections} (robot {self.robot_detections}, cone {self.cone_detections}); "
            f"dropped: {self.unknown_barcodes} unknown barcodes, {self.without_groundtruth} without ground truth, "
            f"{self.merged_duplicates} repeats in a frame; sightings up to {1000 * self.max_time_offset:.0f} ms "
            f"from their stamp, motion correction up to {100 * self.max_motion_correction:.1f} cm",
        ]
        if self.dropped_robots:
            ends = ", ".join(f"{r} (data ends at {t:.1f} s)" for r, t in self.dropped_robots.items())
            lines.append(f"left out of the scenario: {ends}")
        errors = ", ".join(
            f"{r} {e[0]:.2f} m/{e[1]:.1f} deg (NEES {e[2]:.1f})" for r, e in self.odometry_final_error.items()
        )
        lines.append(f"odometry error at the last frame: {errors}")
        return "\n".join(lines)


@dataclass(frozen=True)
class _Window:
    stamps: np.ndarray
    subjects: tuple[int, ...]
    dropped: dict[int, float]


def _window(dataset: Dataset, config: MrclamConfig, start: float, duration: float | None, rate: float) -> _Window:
    if not (math.isfinite(start) and start >= 0):
        raise ValueError(f"start must be a finite number >= 0, got {start}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0, got {duration}")
    origin = dataset.common_start
    t0 = round(origin + start, 6)
    if duration is None:
        available = dataset.common_end - t0
        if available < 0:
            raise ValueError(
                f"start {start:g} s is past the common end of the data ({dataset.common_end - origin:.1f} s)"
            )
        frames = math.floor(available * rate + 1e-9) + 1
    else:
        frames = max(1, round(duration * rate))
    stamps = np.round(t0 + np.arange(frames) / rate, 6)
    if duration is None:
        stamps = stamps[stamps <= dataset.common_end]
    last = float(stamps[-1])
    ending = {s: r.end for s, r in dataset.robots.items() if r.end < last}
    if ending and config.on_data_end == "stop":
        common_end = dataset.common_end
        if common_end < t0:
            raise ValueError(
                f"start {start:g} s is past the common end of the data ({common_end - origin:.1f} s); "
                "use on_data_end: drop to keep the robots whose data goes on"
            )
        keep = stamps <= common_end
        logger.warning(
            "window stopped at %.1f s after the common start, where robot(s) %s run out of data",
            common_end - origin,
            ", ".join(robot_name(s) for s in sorted(ending)),
        )
        stamps = stamps[keep]
        ending = {}
    subjects = tuple(s for s in dataset.robots if s not in ending)
    if not subjects:
        raise ValueError(f"no robot has data over the whole window (start {start:g} s, duration {duration} s)")
    if ending:
        logger.warning(
            "robot(s) %s left out of the scenario: their data ends before the window does",
            ", ".join(f"{robot_name(s)} ({t - origin:.1f} s)" for s, t in sorted(ending.items())),
        )
    return _Window(stamps=stamps, subjects=subjects, dropped={s: t - origin for s, t in ending.items()})


@dataclass
class _Counts:
    unknown: int = 0
    without_truth: int = 0
    merged: int = 0
    robot: int = 0
    cone: int = 0
    max_offset: float = 0.0
    max_shift: float = 0.0


def _robot_detections(
    dataset: Dataset,
    records: RobotRecords,
    tracks: dict[int, GroundTruthTrack],
    stamps: np.ndarray,
    rate: float,
    config: MrclamConfig,
    counts: _Counts,
) -> list[list[Detection]]:
    """Per frame, robot ``records``' detections in its body frame at the frame stamp."""
    per_frame: list[list[Detection]] = [[] for _ in stamps]
    half = 0.5 / rate
    m = records.measurements
    inside = (m[:, 0] >= stamps[0] - half - 1e-6) & (m[:, 0] <= stamps[-1] + half + 1e-6)
    m = m[inside]
    if not len(m):
        return per_frame
    subjects = np.array([dataset.barcodes.get(int(b), -1) for b in m[:, 1]], dtype=int)
    unknown = (subjects <= 0) | (subjects == records.subject)
    counts.unknown += int(unknown.sum())
    keep = ~unknown
    for subject in np.unique(subjects[keep]):
        rows = np.flatnonzero(keep & (subjects == subject))
        _, known = subject_positions(tracks, dataset.landmarks, int(subject), m[rows, 0])
        if int(subject) not in dataset.landmarks and int(subject) not in tracks:
            known[:] = False
        keep[rows[~known]] = False
        counts.without_truth += int((~known).sum())
    rows = np.flatnonzero(keep)
    times = m[rows, 0]
    frames = np.clip(np.rint((times - stamps[0]) * rate).astype(int), 0, len(stamps) - 1)
    offsets = np.abs(times - stamps[frames])
    # Nearest sighting of each subject per frame (ties: the earlier row in the file).
    order = np.lexsort((rows, offsets, subjects[rows], frames))
    chosen = []
    previous = None
    for index in order:
        key = (frames[index], subjects[rows[index]])
        if key == previous:
            counts.merged += 1
            continue
        previous = key
        chosen.append(index)
    chosen = np.array(sorted(chosen, key=lambda i: (frames[i], rows[i])), dtype=int)
    if not len(chosen):
        return per_frame
    rows, times, frames, offsets = rows[chosen], times[chosen], frames[chosen], offsets[chosen]
    ranges, bearings = m[rows, 2], m[rows, 3]
    points = range_bearing_to_point(ranges, bearings)
    sigmas = config.detections.range_sigmas(ranges)
    covs = range_bearing_covariance(ranges, bearings, sigmas, config.detections.bearing_sigma)
    if config.motion_correction:
        poses = dead_reckon(records.odometry, float(stamps[0]), np.concatenate([stamps[frames], times]))
        n = len(times)
        shift = np.array([relative_poses(poses[i], poses[n + i : n + i + 1])[0] for i in range(n)])
        c, s = np.cos(shift[:, 2]), np.sin(shift[:, 2])
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        moved = np.einsum("nij,nj->ni", rot, points) + shift[:, :2]
        counts.max_shift = max(counts.max_shift, float(np.max(np.hypot(*(moved - points).T))))
        points = moved
        covs = rot @ covs @ np.swapaxes(rot, 1, 2)
        covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    counts.max_offset = max(counts.max_offset, float(offsets.max()))
    for k, subject, point, cov in zip(frames, subjects[rows], points, covs, strict=True):
        name = subject_class(int(subject))
        if name == OBJECT_CLASS:
            counts.robot += 1
        else:
            counts.cone += 1
        per_frame[k].append(Detection(name, point, cov))
    return per_frame


def _pose(values: np.ndarray) -> Pose:
    return Pose(float(values[0]), float(values[1]), float(angle_wrap(values[2])))


def import_mrclam(
    directory: str | Path | Dataset,
    out: str | Path,
    *,
    start: float = 0.0,
    duration: float | None = None,
    rate: float | None = None,
    config: MrclamConfig | str | Path | Mapping[str, Any] | None = None,
    progress: bool = False,
    validate: bool = True,
) -> ImportResult:
    """Write the spec log of a window of an MRCLAM dataset (see the module docstring).

    Args:
        directory: the dataset directory (e.g. ``MRCLAM_Dataset6``), or an already loaded :class:`Dataset`.
        out: the MCAP file to write.
        start: window start [s] after the common start of the robots' data.
        duration: window length [s]; None = to the common end of the data.
        rate: frame rate [Hz]; None = ``config.rate_hz`` (10 Hz by default).
        config: a :class:`MrclamConfig`, a YAML file, a mapping, or None for the defaults (dataset 6's
            calibration).
        progress: show a tqdm progress bar on stderr.
        validate: have the writer check every message as a strict reader would.

    Raises:
        DatasetError: a dataset file is missing or malformed (the message names the file and line).
        ValueError: a bad window or rate.
    """
    config_source = config if isinstance(config, str | Path) else None
    config = load_config(config)
    if rate is not None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a finite number > 0, got {rate}")
        config = replace(config, rate_hz=float(rate))
    rate = config.rate_hz
    dataset = directory if isinstance(directory, Dataset) else load_dataset(directory)
    window = _window(dataset, config, float(start), None if duration is None else float(duration), rate)
    stamps = window.stamps
    t0 = float(stamps[0])
    tracks = {s: GroundTruthTrack(r.groundtruth) for s, r in dataset.robots.items()}
    subjects = window.subjects
    names = tuple(robot_name(s) for s in subjects)

    truth = {s: tracks[s].poses(stamps) for s in subjects}
    odometry = {}
    for s in subjects:
        poses, basis = covariance_basis(dataset.robots[s].odometry, t0, stamps)
        odometry[s] = (poses, odometry_covariances(basis, config.odometry.noise()))
    counts = _Counts()
    detections = {
        s: _robot_detections(dataset, dataset.robots[s], tracks, stamps, rate, config, counts) for s in subjects
    }

    # Ground-truth objects: robots while their Vicon track lasts, and the landmarks; observed_by per frame.
    object_subjects = [*dataset.robots, *dataset.landmarks]
    positions = {}
    for o in object_subjects:
        positions[o] = subject_positions(tracks, dataset.landmarks, o, stamps)
    observed = {}
    for o in object_subjects:
        pos, known = positions[o]
        seen = np.zeros((len(subjects), len(stamps)), dtype=bool)
        for i, s in enumerate(subjects):
            if s == o:
                continue
            pose = truth[s]
            c, sn = np.cos(pose[:, 2]), np.sin(pose[:, 2])
            dx, dy = pos[:, 0] - pose[:, 0], pos[:, 1] - pose[:, 1]
            body = np.stack([c * dx + sn * dy, -sn * dx + c * dy], axis=-1)
            b_lo, b_hi = config.bearings_for(s)
            r_max = config.camera.robot_range_max if o <= 5 else config.camera.cone_range_max
            seen[i] = known & in_field_of_view(np.nan_to_num(body), b_lo, b_hi, config.camera.range_min, r_max)
        observed[o] = seen

    scenario = Scenario(
        name=f"mrclam:{dataset.directory.name}:{start:g}s+{len(stamps) / rate:g}s",
        robots=names,
        rate_hz=float(rate),
        object_class=OBJECT_CLASS,
        links=None,
        landmark_class=LANDMARK_CLASS,
        initial_alignment={robot_name(s): _pose(truth[s][0]) for s in subjects},
    )
    out = Path(out)
    sources = [config_source, *(p for p in dataset.directory.iterdir() if p.is_file())]  # the dataset's files
    with LogWriter(out, validate=validate, inputs=sources) as writer:
        writer.write(scenario)
        bar = tqdm(
            range(len(stamps)), desc="import-mrclam", unit="frame", disable=None if progress else True, file=sys.stderr
        )
        for k in bar:
            stamp = float(stamps[k])
            writer.write(GroundTruthPoses(stamp, {robot_name(s): _pose(truth[s][k]) for s in subjects}))
            objects = []
            for o in object_subjects:
                pos, known = positions[o]
                if not known[k]:
                    continue
                by = tuple(names[i] for i in np.flatnonzero(observed[o][:, k]))
                object_id = robot_name(o) if o <= 5 else landmark_name(o)
                objects.append(GroundTruthObject(object_id, subject_class(o), pos[k], by))
            writer.write(GroundTruthObjects(stamp, tuple(objects)))
            for s, name in zip(subjects, names, strict=True):
                poses, covs = odometry[s]
                writer.write(Odometry(name, stamp, _pose(poses[k]), covs[k]))
                writer.write(Detections(name, stamp, tuple(detections[s][k])))
        messages = writer.message_count

    final = {}
    for s, name in zip(subjects, names, strict=True):
        poses, covs = odometry[s]
        true_rel = relative_poses(truth[s][0], truth[s][-1:])[0]
        xi = gtsam.Pose2.Logmap(gtsam.Pose2(*poses[-1]).between(gtsam.Pose2(*true_rel)))
        nees = float(xi @ np.linalg.solve(covs[-1], xi)) if np.linalg.matrix_rank(covs[-1]) == 3 else float("nan")
        final[name] = (float(np.hypot(xi[0], xi[1])), math.degrees(abs(xi[2])), nees)
    result = ImportResult(
        path=out,
        directory=dataset.directory,
        scenario=scenario.name,
        robots=names,
        dropped_robots={robot_name(s): t for s, t in sorted(window.dropped.items())},
        start=float(start),
        start_stamp=t0,
        duration=len(stamps) / rate,
        rate_hz=float(rate),
        frames=len(stamps),
        messages=messages,
        file_bytes=out.stat().st_size,
        detections=counts.robot + counts.cone,
        robot_detections=counts.robot,
        cone_detections=counts.cone,
        merged_duplicates=counts.merged,
        unknown_barcodes=counts.unknown,
        without_groundtruth=counts.without_truth,
        max_time_offset=counts.max_offset,
        max_motion_correction=counts.max_shift,
        odometry_final_error=final,
    )
    logger.info("%s", result.summary())
    return result
