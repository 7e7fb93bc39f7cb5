"""Result objects of :func:`motlee_graph.evaluation.evaluate` (frozen dataclasses) and their JSON form.

Units: metres, seconds, degrees for heading errors. Undefined values (a MOTA without counted objects, a
statistic over no messages) are NaN; :meth:`EvaluationResult.to_dict` writes every non-finite number as
``None`` so the dictionary is strict JSON.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass

from .alignment import NEES_BOUND, AlignmentStats

__all__ = [
    "AlignmentSample",
    "EvaluationResult",
    "MotMetrics",
    "PairAlignment",
    "RobotEvaluation",
    "TeamEvaluation",
    "WindowStats",
    "jsonable",
]


@dataclass(frozen=True)
class MotMetrics:
    """motmetrics' CLEAR MOT and ID metrics for one robot over the whole log.

    ``motp`` is the mean matched distance [m] over matches and switches. ``matches`` is motmetrics'
    ``num_matches`` (MATCH events, without the ``switches``). ``objects`` is the number of object appearances
    (counted object x frame), so ``objects = matches + switches + misses``.
    """

    mota: float
    motp: float
    idf1: float
    precision: float
    recall: float
    false_positives: int
    misses: int
    switches: int
    objects: int
    matches: int
    frames: int


@dataclass(frozen=True)
class WindowStats:
    """Sliding-window MOTA of one robot.

    ``windows`` full windows slide one frame at a time; ``windows_without_objects`` of them have no counted
    object, so no MOTA (NaN in ``mota``), and are left out of ``mean`` and ``min``. ``end_stamps`` is the stamp
    of each window's last frame [s].
    """

    window_seconds: float
    windows: int
    windows_without_objects: int
    mean: float
    min: float
    end_stamps: tuple[float, ...]
    mota: tuple[float, ...]


@dataclass(frozen=True)
class RobotEvaluation:
    """Robot i's scores.

    Attributes:
        frames_missing: LOG frames with no ``/<robot>/tracks`` message in OUT; each was scored as a frame in
            which the robot reports no tracks (all its counted objects are misses).
        tracks_ignored: track reports removed by the don't-care rule (summed over frames).
        odometry_copies_missing: LOG frames whose ``/<robot>/odometry`` has no copy in OUT.
        matched_ids: the id of the track CLEAR MOT paired with each counted object, ``{(LOG frame index,
            object number): track id}`` (object numbers are shared by the robots of one evaluation); for the
            team's id agreement, left out of the JSON.
    """

    robot: str
    mot: MotMetrics
    window: WindowStats
    frames_missing: int
    tracks_ignored: int
    odometry_copies_missing: int
    matched_ids: Mapping[tuple[int, int], str] = field(default_factory=dict, repr=False, compare=False)


@dataclass(frozen=True)
class TeamEvaluation:
    """Team figures: means over robots of MOTA, MOTP, IDF1 and of each robot's window mean and window minimum;
    sums over robots of the counts. ``window_mota`` is the per-window mean over robots, for plotting.
    ``id_agreement``: of every pair of robots that both track an object in a frame, the fraction whose tracks
    carry the same id (over ``id_agreement_pairs`` such pairs; NaN when there are none)."""

    robots: int
    mota: float
    motp: float
    idf1: float
    false_positives: int
    misses: int
    switches: int
    objects: int
    matches: int
    window_mean: float
    window_min: float
    window_end_stamps: tuple[float, ...]
    window_mota: tuple[float, ...]
    frames_missing: int
    id_agreement: float = float("nan")
    id_agreement_pairs: int = 0


@dataclass(frozen=True)
class PairAlignment:
    """Alignment statistics of the ordered pair (robot i, neighbour j), i.e. of ``/<i>/alignment/<j>``."""

    robot: str
    neighbor: str
    stats: AlignmentStats


@dataclass(frozen=True)
class AlignmentSample:
    """One alignment message's error: ``xi = Log(inv(T_est) * T_true)`` [m, m, rad], ``||xi_xy||`` [m],
    ``|xi_theta|`` [deg] and NEES (NaN when the covariance is singular)."""

    stamp: float
    robot: str
    neighbor: str
    xi: tuple[float, float, float]
    translation: float
    heading_deg: float
    nees: float
    singular: bool


@dataclass(frozen=True)
class EvaluationResult:
    """Everything ``motlee-graph evaluate`` reports; see ``docs/log-format.md``, "Scoring protocol"."""

    log_path: str
    output_path: str
    scenario: str
    object_class: str
    robots: tuple[str, ...]
    frames: int
    duration: float
    match_distance: float
    window_seconds: float
    per_robot: tuple[RobotEvaluation, ...]
    team: TeamEvaluation
    alignment: AlignmentStats
    alignment_pairs: tuple[PairAlignment, ...]
    pairs_without_alignment: tuple[tuple[str, str], ...]
    alignment_series: tuple[AlignmentSample, ...]

    def robot(self, name: str) -> RobotEvaluation:
        for entry in self.per_robot:
            if entry.robot == name:
                return entry
        raise KeyError(f"no robot {name!r}; robots: {', '.join(self.robots)}")

    def pair(self, robot: str, neighbor: str) -> AlignmentStats:
        for entry in self.alignment_pairs:
            if (entry.robot, entry.neighbor) == (robot, neighbor):
                return entry.stats
        raise KeyError(f"no alignment messages for {robot} -> {neighbor}")

    def to_dict(self, include_series: bool = True) -> dict:
        """A strict-JSON dictionary (non-finite numbers become None). Without ``include_series`` the per-window
        and per-message series are left out."""
        robots = {}
        for entry in self.per_robot:
            window = asdict(entry.window)
            if not include_series:
                window.pop("end_stamps")
                window.pop("mota")
            robots[entry.robot] = {
                **asdict(entry.mot),
                "window": window,
                "frames_missing": entry.frames_missing,
                "tracks_ignored": entry.tracks_ignored,
                "odometry_copies_missing": entry.odometry_copies_missing,
            }
        team = asdict(self.team)
        if not include_series:
            team.pop("window_end_stamps")
            team.pop("window_mota")
        out = {
            "log": self.log_path,
            "output": self.output_path,
            "scenario": self.scenario,
            "object_class": self.object_class,
            "robots": list(self.robots),
            "frames": self.frames,
            "duration": self.duration,
            "match_distance": self.match_distance,
            "window_seconds": self.window_seconds,
            "tracking": {"robots": robots, "team": team},
            "alignment": {
                "nees_bound": NEES_BOUND,
                "pooled": asdict(self.alignment),
                "pairs": [{"robot": p.robot, "neighbor": p.neighbor, **asdict(p.stats)} for p in self.alignment_pairs],
                "pairs_without_alignment": [list(pair) for pair in self.pairs_without_alignment],
            },
        }
        if include_series:
            out["alignment"]["series"] = [asdict(sample) for sample in self.alignment_series]
        return jsonable(out)


def jsonable(value):
    """``value`` in strict JSON types: non-finite floats become None, tuples lists, dataclasses dicts, mapping
    keys strings and numpy scalars Python numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if is_dataclass(value):
        return jsonable({f.name: getattr(value, f.name) for f in fields(value)})
    if hasattr(value, "item"):  # numpy scalar
        return jsonable(value.item())
    return value
