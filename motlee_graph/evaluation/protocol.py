"""``evaluate(LOG, OUT)``: the log spec's scoring protocol (``docs/log-format.md``, "Scoring protocol").

LOG is the input log with ground truth, OUT a replay output (a copy of ``/scenario`` and the odometry, plus
``/<robot>/tracks`` and ``/<robot>/alignment/<neighbor>``). The LOG frames are the scored frames.

Tracking, per robot i and LOG frame k:

* Robot i's view of the world: ``W_T_Li(k) = GT_T_world_body_i(k) * inv(odom_T_local_body_i(k))`` with the
  odometry of LOG; a track at ``p`` (i's local frame) is at ``W_T_Li(k) * p``.
* Counted objects: ``class == scenario.object_class`` and ``observed_by`` not empty in frame k (anyone's
  observation: ground truth counts team-wide), and ``id != i`` (a robot never counts for itself).
* Every other ground-truth object of the frame (other classes, unobserved objects, robot i itself) is a
  don't-care object: see :func:`motlee_graph.evaluation.mot.frame_matches` for the exact rule.
* A LOG frame without ``/<i>/tracks`` in OUT is scored as i reporting no tracks, and counted in
  ``RobotEvaluation.frames_missing``.
* The remaining tracks and the counted objects go to a ``motmetrics.MOTAccumulator`` (frame id = LOG frame
  index) with Euclidean world distances, NaN beyond the match distance; MOTA, MOTP, IDF1, ... come from
  ``motmetrics.metrics.create().compute`` over the whole log. Sliding windows use the same run's event table
  (:func:`motlee_graph.evaluation.mot.window_mota`).

Alignment: each ``/<i>/alignment/<j>`` message of OUT is compared with ``T_i^j = inv(W_T_Lj) * W_T_Li`` at the
LOG frame within 1 ms of its stamp (:mod:`motlee_graph.evaluation.alignment`).

OUT must belong to LOG: identical ``/scenario``, every OUT frame within 1 ms of a LOG frame, and OUT's odometry
copies equal to LOG's odometry. Otherwise :class:`LogMismatchError` says what differs and where.

OUT must also cover LOG, so that a run that stopped early is never scored as if it had finished
(:class:`IncompleteOutputError`): its last frame must be LOG's last frame, and when OUT has a run record
(:data:`~motlee_graph.io.RUN_METADATA`) with a ``complete`` key, as every output this version writes has, the
record must say ``"true"`` and its ``last_stamp`` must be LOG's last stamp. Outputs without the key (older
versions, other tools) are judged by their frames alone.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import gtsam
import motmetrics
import numpy as np

from ..geometry import angle_wrap, transform_points
from ..io.codec import GT_OBJECTS_TOPIC, GT_POSES_TOPIC, LogFormatError, encode
from ..io.messages import Pose, Tracks
from ..io.reader import STAMP_TOLERANCE, Log, LogReader, read_log, read_run_metadata
from .alignment import AlignmentErrors, AlignmentStats, alignment_errors, alignment_stats
from .groundtruth import true_alignment, world_from_local
from .mot import frame_event_counts, frame_matches, mot_summary, window_mota
from .results import (
    AlignmentSample,
    EvaluationResult,
    MotMetrics,
    PairAlignment,
    RobotEvaluation,
    TeamEvaluation,
    WindowStats,
)

__all__ = ["ODOMETRY_TOLERANCE", "IncompleteOutputError", "LogMismatchError", "evaluate"]

logger = logging.getLogger(__name__)

ODOMETRY_TOLERANCE = 1e-6
"""OUT's odometry copy must equal LOG's odometry to this tolerance [m, rad]."""


class LogMismatchError(ValueError):
    """OUT is not a replay output of LOG (different scenario, stamps or odometry)."""


class IncompleteOutputError(LogMismatchError):
    """OUT does not cover LOG: the run that wrote it stopped early, or says it did not complete."""


@dataclass(frozen=True, eq=False)
class _FrameTruth:
    """Ground truth of one LOG frame: ``W_T_Li`` per robot and the objects (world positions)."""

    stamp: float
    world_from_local: Mapping[str, gtsam.Pose2]
    object_ids: np.ndarray  # (K,) str
    object_positions: np.ndarray  # (K, 2)
    countable: np.ndarray  # (K,) bool: object class and observed by someone (before self-exclusion)


def _load_input(source: Log | str | Path) -> Log:
    """LOG: only its odometry and ground truth are needed (detections are neither read nor validated)."""
    if isinstance(source, Log):
        return source
    robots = LogReader(source).scenario.robots
    return read_log(source, topics=[f"/{robot}/odometry" for robot in robots] + [GT_POSES_TOPIC, GT_OBJECTS_TOPIC])


def _load_output(source: Log | str | Path) -> Log:
    """OUT: every topic, so that tracks or alignments of robots outside the scenario are errors."""
    if isinstance(source, Log):
        return source
    return read_log(source, groundtruth=False)


def _ground_truth(log: Log) -> list[_FrameTruth]:
    scenario = log.scenario
    if not log.frames:
        raise LogFormatError(str(log.path), None, None, "the log has no frames to score")
    truth = []
    for frame in log.frames:
        need = "evaluate needs ground truth and odometry in every frame of LOG"
        if frame.groundtruth_poses is None:
            raise LogFormatError(GT_POSES_TOPIC, frame.stamp, None, f"{log.path}: no message in this frame; {need}")
        if frame.groundtruth_objects is None:
            raise LogFormatError(GT_OBJECTS_TOPIC, frame.stamp, None, f"{log.path}: no message in this frame; {need}")
        poses = {}
        for robot in scenario.robots:
            if robot not in frame.groundtruth_poses.poses:
                raise LogFormatError(GT_POSES_TOPIC, frame.stamp, f"poses.{robot}", f"{log.path}: missing; {need}")
            if robot not in frame.odometry:
                raise LogFormatError(f"/{robot}/odometry", frame.stamp, None, f"{log.path}: no message; {need}")
            poses[robot] = world_from_local(frame.groundtruth_poses.poses[robot], frame.odometry[robot].pose)
        objects = frame.groundtruth_objects.objects
        ids = [o.id for o in objects]
        if len(set(ids)) != len(ids):
            duplicate = next(i for i in ids if ids.count(i) > 1)
            raise LogFormatError(GT_OBJECTS_TOPIC, frame.stamp, "objects", f"object id {duplicate!r} appears twice")
        truth.append(
            _FrameTruth(
                stamp=frame.stamp,
                world_from_local=poses,
                object_ids=np.array(ids, dtype=object),
                object_positions=np.array([o.position for o in objects], dtype=float).reshape(-1, 2),
                countable=np.array(
                    [o.class_name == scenario.object_class and len(o.observed_by) > 0 for o in objects], dtype=bool
                ),
            )
        )
    return truth


def _nearest_frame(stamps: np.ndarray, stamp: float) -> int | None:
    """Index of the LOG frame within :data:`STAMP_TOLERANCE` of ``stamp``, or None."""
    index = int(np.searchsorted(stamps, stamp))
    best = None
    for candidate in (index - 1, index):
        if 0 <= candidate < len(stamps) and abs(stamps[candidate] - stamp) <= STAMP_TOLERANCE:
            if best is None or abs(stamps[candidate] - stamp) < abs(stamps[best] - stamp):
                best = candidate
    return best


def _pose_differs(a: Pose, b: Pose) -> bool:
    return (
        abs(a.x - b.x) > ODOMETRY_TOLERANCE
        or abs(a.y - b.y) > ODOMETRY_TOLERANCE
        or abs(float(angle_wrap(a.theta - b.theta))) > ODOMETRY_TOLERANCE
    )


def _match_output(log: Log, out: Log, stamps: np.ndarray) -> list[int]:
    """LOG frame index of every OUT frame; raises :class:`LogMismatchError` if OUT does not belong to LOG."""
    mismatch = f"{out.path} does not belong to {log.path}"
    ours, theirs = encode(log.scenario), encode(out.scenario)
    if ours != theirs:
        differing = sorted(key for key in ours.keys() | theirs.keys() if ours.get(key) != theirs.get(key))
        details = "; ".join(f"{key}: LOG {ours.get(key)!r}, OUT {theirs.get(key)!r}" for key in differing)
        raise LogMismatchError(f"{mismatch}: /scenario differs ({details})")
    robots = set(log.scenario.robots)
    indices: list[int] = []
    used: dict[int, float] = {}
    for frame in out.frames:
        index = _nearest_frame(stamps, frame.stamp)
        if index is None:
            raise LogMismatchError(f"{mismatch}: OUT has a frame at stamp {frame.stamp:.9f}, LOG has none within 1 ms")
        if index in used:
            raise LogMismatchError(
                f"{mismatch}: OUT frames at stamps {used[index]:.9f} and {frame.stamp:.9f} both fall on the LOG "
                f"frame at {stamps[index]:.9f}"
            )
        used[index] = frame.stamp
        indices.append(index)
        reference = log.frames[index]
        for robot, odometry in frame.odometry.items():
            if robot not in robots:
                raise LogMismatchError(f"{mismatch}: /{robot}/odometry is not a robot of the scenario")
            expected = reference.odometry[robot].pose
            if _pose_differs(odometry.pose, expected):
                raise LogMismatchError(
                    f"{mismatch}: /{robot}/odometry at stamp {frame.stamp:.9f} is {odometry.pose} in OUT but "
                    f"{expected} in LOG"
                )
        for robot in frame.tracks:
            if robot not in robots:
                raise LogMismatchError(f"{mismatch}: /{robot}/tracks at stamp {frame.stamp:.9f}: not a scenario robot")
        for message in frame.alignments:
            if message.robot not in robots or message.neighbor not in robots or message.robot == message.neighbor:
                raise LogMismatchError(
                    f"{mismatch}: /{message.robot}/alignment/{message.neighbor} at stamp {message.stamp:.9f}: "
                    "not a pair of distinct scenario robots"
                )
    return indices


def _check_covers(log: Log, out: Log, record: Mapping[str, str], stamps: np.ndarray) -> None:
    """Raise :class:`IncompleteOutputError` unless OUT covers LOG (the module docstring's rule)."""
    unfinished = f"{out.path} does not cover {log.path}"
    end = float(stamps[-1])
    if record.get("incomplete"):  # e.g. a launched team whose node died: its robot's frames are missing
        raise IncompleteOutputError(f"{unfinished}: its run record says it is incomplete ({record['incomplete']})")
    if "complete" in record:
        if record["complete"] != "true":
            raise IncompleteOutputError(f"{unfinished}: its run record says it is incomplete (no reason recorded)")
        try:
            recorded = float(record.get("last_stamp", "nan"))
        except ValueError:
            recorded = float("nan")
        if not abs(recorded - end) <= STAMP_TOLERANCE:
            raise IncompleteOutputError(
                f"{unfinished}: its run record ends at stamp {record.get('last_stamp')!r}, LOG at {end:.9f}"
            )
    last = out.frames[-1].stamp if out.frames else None
    if last is None or abs(last - end) > STAMP_TOLERANCE:
        written = "it has no frames" if last is None else f"it ends at stamp {last:.9f}"
        missing = len(stamps) if last is None else int(np.sum(stamps > last + STAMP_TOLERANCE))
        version = record.get("motlee_graph")
        origin = f" (written by motlee_graph {version}, which did not record completion)" if version else ""
        raise IncompleteOutputError(
            f"{unfinished}: {written}, {missing} LOG frame(s) before LOG's last frame at {end:.9f}{origin}; "
            "the run that wrote it stopped early: replay again"
        )


def _track_positions(message: Tracks | None) -> tuple[list[str], np.ndarray]:
    if message is None:
        return [], np.zeros((0, 2))
    ids = [t.id for t in message.tracks]
    if len(set(ids)) != len(ids):
        duplicate = next(i for i in ids if ids.count(i) > 1)
        raise LogFormatError(f"/{message.robot}/tracks", message.stamp, "tracks", f"track id {duplicate!r} twice")
    return ids, np.array([t.position for t in message.tracks], dtype=float).reshape(-1, 2)


def _score_robot(
    robot: str,
    truth: list[_FrameTruth],
    tracks: Mapping[int, Tracks],
    object_numbers: dict[str, int],
    match_distance: float,
    window_seconds: float,
    frame_period: float,
    odometry_copies_missing: int,
) -> RobotEvaluation:
    accumulator, frames_missing, ignored, names = _accumulate(robot, truth, tracks, object_numbers, match_distance)
    summary = mot_summary(accumulator, robot)
    counts = frame_event_counts(accumulator.mot_events, len(truth))
    if int(counts.objects.sum()) != summary["num_objects"]:
        raise RuntimeError(
            f"{robot}: per-frame object counts ({int(counts.objects.sum())}) disagree with motmetrics' "
            f"num_objects ({summary['num_objects']})"
        )
    series = window_mota(
        [f.stamp for f in truth],
        counts.misses,
        counts.false_positives,
        counts.switches,
        counts.objects,
        window_seconds,
        frame_period,
    )
    if frames_missing:
        logger.warning(
            "%s: %d of %d LOG frames have no tracks in OUT; scored as no tracks", robot, frames_missing, len(truth)
        )
    return RobotEvaluation(
        robot=robot,
        mot=MotMetrics(
            mota=summary["mota"],
            motp=summary["motp"],
            idf1=summary["idf1"],
            precision=summary["precision"],
            recall=summary["recall"],
            false_positives=summary["num_false_positives"],
            misses=summary["num_misses"],
            switches=summary["num_switches"],
            objects=summary["num_objects"],
            matches=summary["num_matches"],
            frames=summary["num_frames"],
        ),
        window=_window_stats(series, window_seconds),
        frames_missing=int(frames_missing),
        tracks_ignored=int(ignored),
        odometry_copies_missing=odometry_copies_missing,
        matched_ids=_matched_ids(accumulator.mot_events, names),
    )


def _matched_ids(events, names: Mapping[int, str]) -> Mapping[tuple[int, int], str]:
    """The track id that CLEAR MOT paired with each object in each frame: ``{(frame, object number): id}``
    from the MATCH and SWITCH events of a motmetrics event table."""
    paired = events[events["Type"].isin(("MATCH", "SWITCH"))]
    frames = paired.index.get_level_values("FrameId")
    return {
        (int(frame), int(obj)): names[int(hyp)]
        for frame, obj, hyp in zip(frames, paired["OId"], paired["HId"], strict=True)
    }


def team_id_agreement(per_robot: Sequence[RobotEvaluation]) -> tuple[float, int]:
    """How often robots name an object alike: over every frame, every object and every pair of robots that
    both have a track paired with it (CLEAR MOT's pairing, :attr:`RobotEvaluation.matched_ids`), the fraction
    of pairs whose two tracks carry the same id; with the number of such pairs (NaN and 0 when there are none).
    A track handed over from robot to robot keeps its id only where the KCF's exchange carries it."""
    names_by_key: dict[tuple[int, int], list[str]] = {}
    for robot in per_robot:
        for key, name in robot.matched_ids.items():
            names_by_key.setdefault(key, []).append(name)
    pairs = agreeing = 0
    for names in names_by_key.values():
        if len(names) < 2:
            continue
        counts = Counter(names).values()
        pairs += len(names) * (len(names) - 1) // 2
        agreeing += sum(c * (c - 1) // 2 for c in counts)
    return (agreeing / pairs if pairs else float("nan")), pairs


def _accumulate(
    robot: str,
    truth: list[_FrameTruth],
    tracks: Mapping[int, Tracks],
    object_numbers: dict[str, int],
    match_distance: float,
) -> tuple[motmetrics.MOTAccumulator, int, int, dict[int, str]]:
    """The CLEAR MOT events of ``robot``'s tracks frame by frame, with the number of LOG frames without
    tracks in OUT, of tracks ignored near don't-care objects, and the track id of each of motmetrics'
    hypothesis numbers."""
    accumulator = motmetrics.MOTAccumulator(auto_id=False)
    hypothesis_numbers: dict[str, int] = {}  # motmetrics needs numeric ids
    frames_missing = 0
    ignored = 0
    for index, frame in enumerate(truth):
        message = tracks.get(index)
        frames_missing += message is None
        track_ids, local = _track_positions(message)
        world = transform_points(frame.world_from_local[robot], local)
        counted = frame.countable & (frame.object_ids != robot)
        match = frame_matches(world, frame.object_positions[counted], frame.object_positions[~counted], match_distance)
        ignored += match.ignored
        object_ids = [object_numbers.setdefault(str(o), len(object_numbers)) for o in frame.object_ids[counted]]
        hypothesis_ids = [
            hypothesis_numbers.setdefault(track_id, len(hypothesis_numbers))
            for track_id, keep in zip(track_ids, match.keep, strict=True)
            if keep
        ]
        accumulator.update(
            np.array(object_ids, dtype=np.int64), np.array(hypothesis_ids, dtype=np.int64), match.distances, index
        )
    return accumulator, frames_missing, ignored, {number: name for name, number in hypothesis_numbers.items()}


def _window_stats(series, window_seconds: float) -> WindowStats:
    defined = series.mota[np.isfinite(series.mota)]
    return WindowStats(
        window_seconds=window_seconds,
        windows=len(series.mota),
        windows_without_objects=int(len(series.mota) - len(defined)),
        mean=float(np.mean(defined)) if len(defined) else float("nan"),
        min=float(np.min(defined)) if len(defined) else float("nan"),
        end_stamps=tuple(float(s) for s in series.end_stamps),
        mota=tuple(float(v) for v in series.mota),
    )


def _mean(values) -> float:
    values = np.asarray(list(values), dtype=float)
    return float(np.mean(values)) if len(values) else float("nan")


def _team(per_robot: list[RobotEvaluation]) -> TeamEvaluation:
    agreement, pairs = team_id_agreement(per_robot)
    windows = np.array([r.window.mota for r in per_robot], dtype=float).reshape(len(per_robot), -1)
    defined = np.isfinite(windows)
    with np.errstate(invalid="ignore", divide="ignore"):
        team_series = np.where(
            defined.any(axis=0), np.where(defined, windows, 0.0).sum(axis=0) / defined.sum(axis=0), np.nan
        )
    return TeamEvaluation(
        robots=len(per_robot),
        mota=_mean(r.mot.mota for r in per_robot),
        motp=_mean(r.mot.motp for r in per_robot),
        idf1=_mean(r.mot.idf1 for r in per_robot),
        false_positives=sum(r.mot.false_positives for r in per_robot),
        misses=sum(r.mot.misses for r in per_robot),
        switches=sum(r.mot.switches for r in per_robot),
        objects=sum(r.mot.objects for r in per_robot),
        matches=sum(r.mot.matches for r in per_robot),
        window_mean=_mean(r.window.mean for r in per_robot),
        window_min=_mean(r.window.min for r in per_robot),
        window_end_stamps=per_robot[0].window.end_stamps if per_robot else (),
        window_mota=tuple(float(v) for v in team_series),
        frames_missing=sum(r.frames_missing for r in per_robot),
        id_agreement=agreement,
        id_agreement_pairs=pairs,
    )


def _subset(errors: AlignmentErrors, mask: np.ndarray) -> AlignmentErrors:
    return AlignmentErrors(
        xi=errors.xi[mask],
        translation=errors.translation[mask],
        heading_deg=errors.heading_deg[mask],
        nees=errors.nees[mask],
        singular=errors.singular[mask],
    )


def evaluate(
    log: Log | str | Path,
    output: Log | str | Path,
    match_distance: float = 1.0,
    window_seconds: float = 10.0,
) -> EvaluationResult:
    """Score a replay output against its input log with the spec's scoring protocol.

    Args:
        log: LOG, the input log with ground truth (path or :class:`motlee_graph.io.Log`).
        output: OUT, the replay output (path or Log).
        match_distance: CLEAR MOT gate and don't-care radius [m] (the spec's 1.0 m).
        window_seconds: length of the sliding MOTA windows [s] (the spec's 10 s).

    Raises:
        LogFormatError: LOG lacks ground truth or odometry in some frame, or a message breaks the spec.
        LogMismatchError: OUT is not an output of LOG.
        IncompleteOutputError: OUT stops before LOG ends, or its run record says it is incomplete.
    """
    if not match_distance > 0:
        raise ValueError(f"match_distance must be positive, got {match_distance}")
    if not window_seconds > 0:
        raise ValueError(f"window_seconds must be positive, got {window_seconds}")
    log = _load_input(log)
    out = _load_output(output)
    scenario = log.scenario
    truth = _ground_truth(log)
    stamps = np.array([f.stamp for f in truth])
    indices = _match_output(log, out, stamps)
    _check_covers(log, out, {} if isinstance(output, Log) else read_run_metadata(output), stamps)

    tracks, missing = _output_by_robot(out, scenario.robots, indices, len(truth))
    numbers: dict[str, int] = {}  # object ids as motmetrics' numbers, shared by the robots
    period = 1.0 / scenario.rate_hz
    per_robot = [
        _score_robot(robot, truth, tracks[robot], numbers, match_distance, window_seconds, period, missing[robot])
        for robot in scenario.robots
    ]

    alignment, pair_stats, without, series = _score_alignments(log, out, stamps)
    return EvaluationResult(
        log_path=str(log.path),
        output_path=str(out.path),
        scenario=scenario.name,
        object_class=scenario.object_class,
        robots=tuple(scenario.robots),
        frames=len(truth),
        duration=float(stamps[-1] - stamps[0]),
        match_distance=float(match_distance),
        window_seconds=float(window_seconds),
        per_robot=tuple(per_robot),
        team=_team(per_robot),
        alignment=alignment,
        alignment_pairs=pair_stats,
        pairs_without_alignment=without,
        alignment_series=series,
    )


def _output_by_robot(
    out: Log, robots: tuple[str, ...] | list[str], indices, frames: int
) -> tuple[dict[str, dict[int, Tracks]], dict[str, int]]:
    """OUT's tracks per robot by LOG frame index, and how many of the ``frames`` odometry copies of each robot
    OUT lacks (with a warning)."""
    tracks: dict[str, dict[int, Tracks]] = {robot: {} for robot in robots}
    odometry_copies = dict.fromkeys(robots, 0)
    for index, frame in zip(indices, out.frames, strict=True):
        for robot, message in frame.tracks.items():
            tracks[robot][index] = message
        for robot in frame.odometry:
            odometry_copies[robot] += 1
    for robot, copies in odometry_copies.items():
        if copies < frames:
            logger.warning("%s: OUT has %d of %d odometry copies of /%s/odometry", out.path, copies, frames, robot)
    return tracks, {robot: frames - copies for robot, copies in odometry_copies.items()}


def _score_alignments(
    log: Log, out: Log, stamps: np.ndarray
) -> tuple[AlignmentStats, tuple[PairAlignment, ...], tuple[tuple[str, str], ...], tuple[AlignmentSample, ...]]:
    """OUT's alignment messages against the true alignment at their LOG frame: the errors pooled and per
    ordered pair, the pairs without messages, and every message's error."""
    scenario = log.scenario
    messages = out.alignments()
    estimates, truths, covariances = [], [], []
    for message in messages:
        index = _nearest_frame(stamps, message.stamp)
        if index is None:
            raise LogMismatchError(
                f"{out.path} does not belong to {log.path}: /{message.robot}/alignment/{message.neighbor} at stamp "
                f"{message.stamp:.9f} has no LOG frame within 1 ms"
            )
        frame = log.frames[index]
        estimates.append(message.transform)
        truths.append(true_alignment(frame.groundtruth_poses.poses, frame.odometry, message.robot, message.neighbor))
        covariances.append(message.covariance)
    errors = alignment_errors(estimates, truths, covariances)
    order = {robot: position for position, robot in enumerate(scenario.robots)}
    pairs = sorted({(m.robot, m.neighbor) for m in messages}, key=lambda p: (order[p[0]], order[p[1]]))
    pair_of = np.array([f"{m.robot}\0{m.neighbor}" for m in messages], dtype=object)
    pair_stats = tuple(
        PairAlignment(robot, neighbor, alignment_stats(_subset(errors, pair_of == f"{robot}\0{neighbor}")))
        for robot, neighbor in pairs
    )
    expected = [(robot, neighbor) for robot in scenario.robots for neighbor in scenario.neighbors(robot)]
    without = tuple(pair for pair in expected if pair not in set(pairs))
    if without:
        logger.warning("%s: no alignment messages for %s", out.path, ", ".join(f"{i}->{j}" for i, j in without))
    series = tuple(
        AlignmentSample(
            stamp=float(message.stamp),
            robot=message.robot,
            neighbor=message.neighbor,
            xi=tuple(float(v) for v in errors.xi[n]),
            translation=float(errors.translation[n]),
            heading_deg=float(errors.heading_deg[n]),
            nees=float(errors.nees[n]),
            singular=bool(errors.singular[n]),
        )
        for n, message in enumerate(messages)
    )
    return alignment_stats(errors), pair_stats, without, series
