"""Pedestrian trajectories: real ETH/UCY segments chained inside the arena, or a synthetic walker, kept apart.

Real trajectories (:func:`load_trajectories`) are split into tracks of consecutive 0.4 s samples. A
simulated pedestrian (:func:`chain_segments`) is a chain of segments cut from random tracks: each segment is
mapped into the arena by a rigid transform (a rotation about its first point, then a translation to the end
of the previous segment) so that it stays inside the arena margin; among a few random candidate segments
and all rotations that fit, the chain takes the one that best keeps the walking direction and pace. The
chain's knots are interpolated with PCHIP, which does not overshoot its knots, and smoothed lightly with a
Gaussian (which averages positions), so the path stays in the arena too.

The synthetic walker (:func:`synthetic_walk`) visits random waypoints at a random walking speed and pauses
at some of them; the same PCHIP interpolation smooths its corners.

People keep a personal distance. :func:`simulate_pedestrians` generates the pedestrians one after another;
each new one avoids those already generated (:class:`Clearance`): a placement (segment, rotation, or
waypoint leg) is only a candidate as far as it keeps ``min_separation`` plus a small margin from all of
them at the same times, checked every 0.1 s along the straight lines between its knots. When nothing fits,
the pedestrian stands still for a moment (if standing there is clear) and tries again, or backs up by a
segment. The finished path is then checked exactly, at every frame as written; should the smoothing have
brought it closer than ``min_separation`` to someone (rare, thanks to the margin), the chain is cut back to
a little before that moment and grown again. A pedestrian for whom no real segments can be made to fit falls
back to the synthetic walker with the same constraint. Everything draws from the pedestrian's own random
stream, so the result is deterministic per seed.

All positions are in the world frame [m]; times in seconds from the start of the run.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.ndimage import gaussian_filter1d

from motlee_graph.config.loader import ConfigError

from .config import ArenaConfig, PedestriansConfig
from .rounding import POSITION_DECIMALS, round_fixed

__all__ = [
    "CLEARANCE_MARGIN",
    "ETH_UCY_FRAME_RATE",
    "SMOOTHING",
    "Clearance",
    "PlacementError",
    "Track",
    "bundled_trajectory_dir",
    "chain_segments",
    "load_trajectories",
    "min_separation",
    "pedestrian_positions",
    "simulate_pedestrians",
    "synthetic_walk",
    "written_positions",
]

logger = logging.getLogger(__name__)

ETH_UCY_FRAME_RATE = 25.0
"""ETH/UCY frame ids count video frames at 25 per second (annotated every 10th frame = 0.4 s)."""

SMOOTHING = 0.4
"""Standard deviation [s] of the Gaussian smoothing of pedestrian paths (see :func:`pedestrian_positions`)."""
_GRID = 0.1
_MIN_TRACK_SAMPLES = 4
_ANGLE_CANDIDATES = 72
_CANDIDATE_SEGMENTS = 8
_SHARP_TURN = math.radians(100.0)
_GOAL_REACHED = 2.0
_SETTING_OFF = 1.0
_WALKING = 0.3
"""Below this speed [m/s] at the end of a segment, the pedestrian counts as standing."""
CLEARANCE_MARGIN = 0.05
"""Extra distance [m] a candidate placement keeps from the other pedestrians. Placements are checked along the
straight lines between their knots; the margin covers the corners that the PCHIP and Gaussian smoothing round
off, so that the exact check of the finished path rarely needs a repair."""
_PAUSE = 1.0
"""How long [s] a pedestrian for whom no placement fits stands still before trying again."""
_MAX_PAUSES = 5
"""Consecutive pauses after which a stuck pedestrian backs up instead."""
_LOOKAHEAD = 3.0
"""How far ahead [s] a pedestrian checks that standing where it is stays clear (longer than any dwell)."""
_BACKOFF = 2.0
"""How far [s] before a separation breach of the finished path the chain is cut back (more on repeats)."""
_MAX_FAILURES = 400
"""Dead ends (nothing fits, breaches) after which a pedestrian's generation gives up."""
_CANDIDATE_TARGETS = 20
"""Waypoints the synthetic walker tries per leg."""
_CHECK_BATCH = 12
"""Rotations checked for clearance at a time (best score first)."""


@dataclass(frozen=True)
class Track:
    """One pedestrian's uninterrupted real trajectory: ``times`` (N,) [s] and ``positions`` (N, 2) [m]."""

    source: str
    pedestrian: int
    times: np.ndarray = field(repr=False)
    positions: np.ndarray = field(repr=False)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])


def bundled_trajectory_dir() -> Path:
    """The ETH/UCY excerpt shipped with the simulator, ``frontends/simulator/eth_ucy/`` (package data, so that an
    installed simulator writes the same logs as a checkout)."""
    return Path(str(resources.files(__package__).joinpath("eth_ucy")))


def _parse(path: Path) -> np.ndarray:
    """Rows (frame, pedestrian, x, y) of a TAB ``frame ped x y`` file or an ETH ``obsmat`` file."""
    rows = []
    for line_number, line in enumerate(path.read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        try:
            values = [float(v) for v in parts]
        except ValueError:
            raise ValueError(f"{path}:{line_number}: not a number in {line!r}") from None
        if len(values) == 4:
            rows.append(values)
        elif len(values) == 8:  # obsmat: frame ped x z y vx vz vy
            rows.append([values[0], values[1], values[2], values[4]])
        else:
            raise ValueError(f"{path}:{line_number}: expected 4 (frame ped x y) or 8 (obsmat) columns")
    if not rows:
        raise ValueError(f"{path}: no trajectory rows")
    return np.asarray(rows)


def load_trajectories(paths: list[Path] | tuple[Path, ...]) -> list[Track]:
    """Uninterrupted tracks (at least 4 samples) from ETH/UCY files, in a deterministic order.

    A pedestrian's rows are split where frames are missing (a gap of more than one annotation step).
    """
    tracks: list[Track] = []
    for path in paths:
        rows = _parse(Path(path))
        frame_steps = np.diff(np.unique(rows[:, 0]))
        step = float(np.min(frame_steps)) if len(frame_steps) else 10.0
        for pedestrian in np.unique(rows[:, 1]):
            mine = rows[rows[:, 1] == pedestrian]
            mine = mine[np.argsort(mine[:, 0], kind="stable")]
            breaks = np.flatnonzero(np.diff(mine[:, 0]) > 1.5 * step) + 1
            for piece in np.split(mine, breaks):
                if len(piece) < _MIN_TRACK_SAMPLES:
                    continue
                times = (piece[:, 0] - piece[0, 0]) / ETH_UCY_FRAME_RATE
                tracks.append(Track(Path(path).name, int(pedestrian), times, piece[:, 2:4].copy()))
    return tracks


class PlacementError(ValueError):
    """No path for a pedestrian stays inside the arena (and clear of the others) within the search budget."""


def written_positions(knot_times: np.ndarray, knot_points: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Positions (N, 2) [m] at ``times`` exactly as written to the log (:func:`pedestrian_positions`, rounded)."""
    return round_fixed(pedestrian_positions(knot_times, knot_points, times), POSITION_DECIMALS)


def min_separation(people: np.ndarray) -> float:
    """Smallest centre-to-centre distance [m] between two pedestrians at the same frame; ``people`` (P, N, 2).

    ``inf`` with fewer than two pedestrians.
    """
    people = np.asarray(people, dtype=float)
    best = math.inf
    for i in range(len(people)):
        for j in range(i + 1, len(people)):
            best = min(best, float(np.min(np.hypot(*(people[i] - people[j]).T), initial=math.inf)))
    return best


class Clearance:
    """The pedestrians generated so far, from whom the next one keeps at least ``separation`` [m].

    Candidate placements are checked (:meth:`clear`, :meth:`blocked_from`) against the others' paths on the
    0.1 s grid of :func:`pedestrian_positions`, with ``margin`` [m] to spare; a finished path is checked
    exactly (:meth:`first_breach`) at the frame ``times`` (N,) [s], with positions rounded as written. Times
    after the last frame are not constrained.
    """

    def __init__(self, separation: float, times: np.ndarray, margin: float = CLEARANCE_MARGIN):
        self.separation = float(separation)
        self.margin = float(margin)
        self.times = np.asarray(times, dtype=float)
        self.horizon = float(self.times.max(initial=0.0))
        self._grid_times = np.arange(0.0, self.horizon + _GRID + 1e-9, _GRID)
        self._grid = np.zeros((len(self._grid_times), 0, 2))  # (G, Q, 2)
        self._frames = np.zeros((len(self.times), 0, 2))  # (N, Q, 2)

    @property
    def count(self) -> int:
        """How many pedestrians have been added."""
        return self._grid.shape[1]

    @property
    def positions(self) -> np.ndarray:
        """The added pedestrians' written positions (Q, N, 2) [m] at the frames."""
        return np.swapaxes(self._frames, 0, 1).copy()

    def add(self, knot_times: np.ndarray, knot_points: np.ndarray) -> np.ndarray:
        """Add a finished pedestrian (its knots); returns its written positions (N, 2) at the frames."""
        frames = written_positions(knot_times, knot_points, self.times)
        grid = pedestrian_positions(knot_times, knot_points, self._grid_times)
        self._grid = np.concatenate([self._grid, grid[:, None, :]], axis=1)
        self._frames = np.concatenate([self._frames, frames[:, None, :]], axis=1)
        return frames

    def _others(self, times: np.ndarray) -> np.ndarray:
        """The others' positions (..., Q, 2) at ``times`` (...), linear between grid points."""
        index = np.clip(times / _GRID, 0.0, len(self._grid_times) - 1.0)
        low = np.floor(index).astype(int)
        high = np.minimum(low + 1, len(self._grid_times) - 1)
        fraction = (index - low)[..., None, None]
        return self._grid[low] * (1.0 - fraction) + self._grid[high] * fraction

    def clear(self, times: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Mask (...): whether ``points`` (..., 2) at ``times`` (...) [s] keep ``separation + margin`` from all."""
        times = np.asarray(times, dtype=float)
        if self.count == 0:
            return np.ones(times.shape, dtype=bool)
        # Many candidates share their times (all rotations without a dwell): interpolate each time once.
        unique, inverse = np.unique(times, return_inverse=True)
        offsets = np.asarray(points, dtype=float)[..., None, :] - self._others(unique)[inverse.reshape(times.shape)]
        gap = np.min(np.hypot(offsets[..., 0], offsets[..., 1]), axis=-1)
        return (gap >= self.separation + self.margin) | (times > self.horizon)

    def blocked_from(self, point: np.ndarray, start: float, span: float) -> float:
        """The first time [s] in [start, start + span] (every 0.1 s and at the end) at which standing at
        ``point`` is not clear, or ``inf``."""
        if self.count == 0:
            return math.inf
        times = np.union1d(start + np.arange(0.0, span, _GRID), [start + span])
        ok = self.clear(times, np.broadcast_to(np.asarray(point, dtype=float), (len(times), 2)))
        bad = np.flatnonzero(~ok)
        return float(times[bad[0]]) if len(bad) else math.inf

    def first_breach(self, knot_times: np.ndarray, knot_points: np.ndarray) -> float | None:
        """The first frame time [s] at which the written path of these knots comes closer than ``separation``
        to one of the others, or None."""
        if self.count == 0 or len(self.times) == 0:
            return None
        mine = written_positions(knot_times, knot_points, self.times)
        offsets = mine[:, None, :] - self._frames
        gap = np.min(np.hypot(offsets[..., 0], offsets[..., 1]), axis=-1)
        bad = np.flatnonzero(gap < self.separation)
        return float(self.times[bad[0]]) if len(bad) else None


def _active(clearance: Clearance | None) -> Clearance | None:
    return clearance if clearance is not None and clearance.count > 0 else None


def _dense(times: np.ndarray) -> np.ndarray:
    """Times every 0.1 s from ``times[0]`` to ``times[-1]``, and the knot ``times`` themselves (sorted)."""
    return np.union1d(np.arange(times[0], times[-1], _GRID), times)


def _along(times: np.ndarray, points: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Straight-line interpolation of knots ``points`` (..., K, 2) at ``times`` (K,) to ``at`` (D,): (..., D, 2)."""
    index = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    t0, t1 = times[index], times[index + 1]
    fraction = np.clip((at - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)[:, None]
    return points[..., index, :] * (1.0 - fraction) + points[..., index + 1, :] * fraction


def _heading(displacements: np.ndarray) -> float | None:
    """Direction [rad] of the first displacement longer than 5 cm, or None if the segment stands still."""
    lengths = np.hypot(displacements[:, 0], displacements[:, 1])
    moving = np.flatnonzero(lengths > 0.05)
    if len(moving) == 0:
        return None
    d = displacements[moving[0]]
    return math.atan2(d[1], d[0])


def _final_heading(points: np.ndarray) -> float | None:
    """Direction [rad] of the last step longer than 5 cm of a path (N, 2), or None."""
    return _heading(np.diff(points, axis=0)[::-1])


def _rotations(relative: np.ndarray, start: np.ndarray, base: float, jitter: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate placements of ``relative`` ((N, 2), relative to its first point) at ``start``: rotations by
    ``base + offset`` for offsets spread over the circle. Returns offsets (A,) and placements (A, N, 2)."""
    offsets = np.linspace(-math.pi, math.pi, _ANGLE_CANDIDATES, endpoint=False) + jitter
    angles = base + offsets
    c, s = np.cos(angles), np.sin(angles)
    x, y = relative[:, 0], relative[:, 1]
    placed = np.stack([c[:, None] * x - s[:, None] * y, s[:, None] * x + c[:, None] * y], axis=2) + start
    return offsets, placed


def _clear_prefix(
    clearance: Clearance,
    relative_times: np.ndarray,
    placed: np.ndarray,
    prefix: np.ndarray,
    starts: np.ndarray,
    blocked: float,
) -> np.ndarray:
    """Per placement (B, N, 2) walked from ``starts`` (B,) [s] at ``relative_times`` (N,): the longest part of its
    ``prefix`` (B,) that keeps clear of the others, checked every 0.1 s on the straight lines between knots, and
    ends at a knot where standing still for ``_PAUSE`` would be clear (so that a pedestrian never walks into a
    dead end); 0 where the start comes at or after ``blocked`` [s]."""
    along = _dense(relative_times)
    ok = clearance.clear(starts[:, None] + along[None, :], _along(relative_times, placed, along))
    first_bad = np.where(ok.all(axis=1), math.inf, along[np.argmin(ok, axis=1)])
    clear = np.minimum(prefix, np.searchsorted(relative_times, first_bad, side="left"))
    clear[starts >= blocked] = 0
    pause = np.linspace(0.0, _PAUSE, 5)  # coarse: a pause is checked every 0.1 s when it is taken
    when = starts[:, None, None] + relative_times[None, :, None] + pause[None, None, :]
    standable = clearance.clear(when, np.broadcast_to(placed[:, :, None, :], (*when.shape, 2))).all(axis=2)
    usable = (np.arange(len(relative_times))[None, :] < clear[:, None]) & standable
    return np.where(usable.any(axis=1), len(relative_times) - np.argmax(usable[:, ::-1], axis=1), 0)


def _fit(
    relative: np.ndarray,
    relative_times: np.ndarray,
    start: np.ndarray,
    now: float,
    heading: float | None,
    goal: np.ndarray,
    bounds: tuple[float, float, float, float],
    min_samples: int,
    rng: np.random.Generator,
    clearance: Clearance | None = None,
    blocked: float = math.inf,
) -> tuple[float, int, np.ndarray, float] | None:
    """Place ``relative`` ((N, 2) at ``relative_times`` (N,), relative to its first point) at ``start`` at
    time ``now`` by a rotation.

    Each candidate rotation scores ``turn + aim``: ``turn`` [rad] is how far the window's initial walking
    direction turns from ``heading`` (0 if None), ``aim`` [rad] how far its overall displacement points away
    from ``goal``. A rotation that turns sharply (more than 100 degrees) starts after a dwell at ``start``
    (0.5 s plus 0.3 s per radian of turn), as people stop before they turn back. Its usable part is the
    longest prefix that stays inside ``bounds`` and, with ``clearance``, keeps clear of the other pedestrians
    (checked every 0.1 s along the straight lines between knots; the dwell must end before ``blocked``, the
    moment standing at ``start`` stops being clear, and the prefix must end where standing still for a pause
    would be clear, so that the pedestrian never walks into a dead end). The best-scoring rotation that keeps
    the whole window wins; failing that, the best one keeping ``min(N, min_samples)`` points; failing that,
    the one keeping the most. Returns ``(score, prefix length, placed prefix, dwell [s])``, or None if no
    rotation keeps even 2 points.
    """
    own = _heading(relative - relative[0])
    if heading is None or own is None:
        base = rng.uniform(-math.pi, math.pi)
        heading = None
    else:
        base = heading - own
    jitter = rng.uniform(-0.5, 0.5) * (2 * math.pi / _ANGLE_CANDIDATES)
    offsets, placed = _rotations(relative, start, base, jitter)
    x0, x1, y0, y1 = bounds
    inside = (placed[..., 0] >= x0) & (placed[..., 0] <= x1) & (placed[..., 1] >= y0) & (placed[..., 1] <= y1)
    # Length of the leading run of points inside, per rotation.
    prefix = np.where(inside.all(axis=1), inside.shape[1], np.argmin(inside, axis=1))
    turn = np.abs(np.remainder(offsets + math.pi, 2 * math.pi) - math.pi) if heading is not None else 0 * offsets
    dwell = np.where(turn > _SHARP_TURN, 0.5 + 0.3 * turn, 0.0)
    score = np.abs(offsets) if heading is not None else np.zeros_like(offsets)
    displacement = relative[-1] - relative[0]
    if np.hypot(*displacement) > 0.5:
        direction = math.atan2(displacement[1], displacement[0]) + base + offsets
        to_goal = math.atan2(goal[1] - start[1], goal[0] - start[0])
        score = score + np.abs(np.remainder(direction - to_goal + math.pi, 2 * math.pi) - math.pi)
    n = inside.shape[1]
    if clearance is not None:
        # Check the rotations in order of score, a batch at a time, and stop at the first that keeps the whole
        # window: it is the one chosen below, so the rest need no checking (same result, much faster).
        order = np.flatnonzero(prefix >= 2)
        order = order[np.argsort(score[order], kind="stable")]
        checked = np.zeros_like(prefix)
        for first in range(0, len(order), _CHECK_BATCH):
            rows = order[first : first + _CHECK_BATCH]
            checked[rows] = _clear_prefix(
                clearance, relative_times, placed[rows], prefix[rows], now + dwell[rows], blocked
            )
            if np.any(checked[rows] == n):
                break
        prefix = checked
    if prefix.max() < 2:
        return None
    n = inside.shape[1]
    for good in (np.flatnonzero(prefix == n), np.flatnonzero(prefix >= min(n, min_samples))):
        if len(good):
            best = good[np.argmin(score[good])]
            break
    else:
        longest = np.flatnonzero(prefix == prefix.max())
        best = longest[np.argmin(score[longest])]
    keep = int(prefix[best])
    return float(score[best]), keep, placed[best, :keep], float(dwell[best])


def _path_length(points: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T))) if len(points) > 1 else 0.0


def _speed(points: np.ndarray, times: np.ndarray, at_end: bool) -> float:
    """Walking speed [m/s] over the first (or last) step of a path."""
    if len(points) < 2:
        return 0.0
    a, b = (-2, -1) if at_end else (0, 1)
    return float(np.hypot(*(points[b] - points[a])) / max(times[b] - times[a], 1e-9))


@dataclass(frozen=True)
class _Piece:
    """A stretch of a pedestrian's path: knots at ``times`` (K,) [s], ``points`` (K, 2) [m], and the walker's
    state at its end (walking direction [rad] or None when standing, speed [m/s], goal)."""

    times: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    heading: float | None = None
    speed: float = 0.0
    goal: np.ndarray | None = field(default=None, repr=False)

    @property
    def end(self) -> float:
        return float(self.times[-1])

    @property
    def point(self) -> np.ndarray:
        return self.points[-1]


def _random_start(
    bounds: tuple[float, float, float, float], rng: np.random.Generator, clearance: Clearance | None
) -> _Piece:
    """A uniform starting point inside ``bounds`` where standing for a moment at time 0 is clear."""
    x0, x1, y0, y1 = bounds
    for _ in range(1000):
        start = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if clearance is None or clearance.blocked_from(start, 0.0, _PAUSE) == math.inf:
            return _Piece(np.array([0.0]), start.reshape(1, 2))
    raise PlacementError("no free starting point in the arena")


def _walk(
    first: Callable[[], _Piece],
    propose: Callable[[_Piece], _Piece | None],
    duration: float,
    clearance: Clearance | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Grow a path from ``first()`` by ``propose(last piece)`` until it covers ``duration`` [s].

    When nothing fits, the pedestrian stands still for ``_PAUSE`` if that is clear (at most ``_MAX_PAUSES``
    times in a row), otherwise the last piece is dropped. With ``clearance``, the finished path is checked at
    every frame; at a breach the path is cut back to ``_BACKOFF`` (more on repeats) before it and grown again.
    Raises :class:`PlacementError` after ``_MAX_FAILURES`` dead ends. Returns knot times (M,) and points (M, 2).
    """
    pieces = [first()]
    failures = breaches = 0

    def fail() -> None:
        nonlocal failures
        failures += 1
        if failures > _MAX_FAILURES:
            raise PlacementError(f"no path found after {_MAX_FAILURES} dead ends")

    while True:
        pauses = 0
        while pieces[-1].end < duration:
            piece = propose(pieces[-1])
            if piece is not None:
                pieces.append(piece)
                pauses = 0
                continue
            fail()
            last = pieces[-1]
            if pauses < _MAX_PAUSES and (
                clearance is None or clearance.blocked_from(last.point, last.end, _PAUSE) == math.inf
            ):
                pieces.append(_Piece(np.array([last.end + _PAUSE]), last.points[-1:], None, 0.0, last.goal))
                pauses += 1
            elif len(pieces) > 1:
                pieces.pop()
                pauses = 0
            else:
                pieces[0] = first()
        times = np.concatenate([p.times for p in pieces])
        points = np.concatenate([p.points for p in pieces])
        breach = None if clearance is None else clearance.first_breach(times, points)
        if breach is None:
            logger.debug(
                "path of %d pieces after %d dead ends (%d separation repairs)", len(pieces), failures, breaches
            )
            return times, points
        fail()
        breaches += 1
        cut = breach - _BACKOFF * (1 + breaches // 4)
        while len(pieces) > 1 and pieces[-1].end > cut:
            pieces.pop()
        if pieces[-1].end > cut:
            pieces[0] = first()


def chain_segments(
    tracks: list[Track],
    config: PedestriansConfig,
    arena: ArenaConfig,
    duration: float,
    rng: np.random.Generator,
    clearance: Clearance | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Knot times (M,) [s] and positions (M, 2) [m] covering [0, duration] for one pedestrian.

    The first segment starts at a uniformly random point inside the margin. The pedestrian heads for a goal point
    drawn uniformly inside the margin, and for a new one once within 2 m of it (so that pedestrians roam the whole
    room instead of sliding along the walls). For each next segment, ``_CANDIDATE_SEGMENTS`` random windows (a track
    drawn in proportion to its duration, a random start, a random length between the configured segment durations)
    are each placed at the end of the chain by the rotation of :func:`_fit`, which trades turning away from the
    current walking direction against heading away from the goal, keeping the window inside the margin (it is cut
    where it would leave) and, with ``clearance``, clear of the pedestrians generated before (it is cut before it
    would come too close). A window in which the person mostly stands (mean speed under 0.3 m/s) is only a candidate
    with probability ``pause_probability``, which sets how often pedestrians pause (the recordings' own mix, with
    people waiting in a hotel lobby, would have them stand still a third of the time once walking windows are cut at
    the walls). The window with the lowest ``score + |speed change| [m/s]`` wins (the speed change is measured from
    at least 1 m/s, so a pedestrian who has stopped sets off walking). Where the chain turns sharply (by more than
    100 degrees), the pedestrian stops for a moment first (a dwell of 0.5 s plus 0.3 s per radian of turn), as
    people do, instead of reversing at full speed. When no window fits, the pedestrian pauses or backs up, and a
    finished path that breaches the separation is repaired (see the module docstring).

    Raises :class:`PlacementError` if no path is found.
    """
    if not tracks:
        raise ValueError("no real trajectories to chain")
    if config.speed_scale != 1.0:  # played back faster or slower; at 1 the recorded times stay bit for bit
        tracks = [replace(t, times=t.times / config.speed_scale) for t in tracks]
    bounds = arena.inner_bounds()
    x0, x1, y0, y1 = bounds
    min_samples = max(2, int(config.segment_min_duration / 0.4) + 1)
    # Tracks are drawn in proportion to their duration: a random moment of the recordings.
    weights = np.array([t.duration for t in tracks])
    cumulative = np.cumsum(weights / weights.sum())
    avoid = _active(clearance)

    def propose(last: _Piece) -> _Piece | None:
        start, now, heading, speed, goal = last.point, last.end, last.heading, last.speed, last.goal
        if goal is None or np.hypot(*(goal - start)) < _GOAL_REACHED:
            goal = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        blocked = math.inf if avoid is None else avoid.blocked_from(start, now, _LOOKAHEAD)
        best = None
        for _ in range(_CANDIDATE_SEGMENTS):
            track = tracks[min(int(np.searchsorted(cumulative, rng.uniform())), len(tracks) - 1)]
            span = min(rng.uniform(config.segment_min_duration, config.segment_max_duration), track.duration)
            first = rng.uniform(0.0, track.duration - span)
            keep = (track.times >= first - 1e-9) & (track.times <= first + span + 1e-9)
            seg_times = track.times[keep] - track.times[keep][0]
            seg_points = track.positions[keep] - track.positions[keep][0]
            standing = _path_length(seg_points) < _WALKING * max(float(seg_times[-1]), 1e-9)
            if rng.uniform() >= config.pause_probability and standing:
                continue
            if len(seg_times) < 2:
                continue
            fit = _fit(seg_points, seg_times, start, now, heading, goal, bounds, min_samples, rng, avoid, blocked)
            if fit is None:
                continue
            score, n, placed, dwell = fit
            seg_times = seg_times[:n]
            # Keep the pace; a pedestrian who has stopped sets off at a normal pace (pauses come from the filter).
            cost = score + abs(_speed(placed, seg_times, at_end=False) - max(speed, _SETTING_OFF))
            if best is None or cost < best[0]:
                best = (cost, seg_times, placed, dwell)
        if best is None:
            return None
        _, seg_times, placed, dwell = best
        times, points = now + dwell + seg_times[1:], placed[1:]
        if dwell > 0:
            times = np.concatenate([[now + dwell], times])
            points = np.concatenate([start.reshape(1, 2), points])
        end_speed = _speed(placed, seg_times, at_end=True)
        return _Piece(times, points, _final_heading(placed) if end_speed >= _WALKING else None, end_speed, goal)

    return _walk(lambda: _random_start(bounds, rng, avoid), propose, duration, avoid)


def synthetic_walk(
    config: PedestriansConfig,
    arena: ArenaConfig,
    duration: float,
    rng: np.random.Generator,
    clearance: Clearance | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Knot times (M,) [s] and positions (M, 2) [m] of a random-waypoint walk covering [0, duration].

    Waypoints are uniform inside the margin and at least 1.5 m apart; each leg is walked at a speed drawn
    from ``walk_speed``; after a leg the walker pauses with ``pause_probability`` for a time drawn from
    ``pause_duration``. With ``clearance``, a leg (and a pause) is only taken if it keeps clear of the
    pedestrians generated before; when none of ``_CANDIDATE_TARGETS`` waypoints does, the walker pauses or
    backs up as :func:`chain_segments` does. Raises :class:`PlacementError` if no path is found.
    """
    bounds = arena.inner_bounds()
    x0, x1, y0, y1 = bounds
    shortest = min(1.5, 0.5 * min(x1 - x0, y1 - y0))
    avoid = _active(clearance)

    def propose(last: _Piece) -> _Piece | None:
        position, now = last.point, last.end
        for _ in range(_CANDIDATE_TARGETS):
            target = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            distance = float(np.hypot(*(target - position)))
            if distance < shortest:
                continue
            leg = distance / rng.uniform(*config.walk_speed)
            if avoid is not None:
                along = _dense(np.array([0.0, leg]))
                if not avoid.clear(now + along, position + np.outer(along / leg, target - position)).all():
                    continue
                if avoid.blocked_from(target, now + leg, _PAUSE) < math.inf:
                    continue
            times, points = [now + leg], [target]
            if rng.uniform() < config.pause_probability:
                pause = rng.uniform(*config.pause_duration)
                if avoid is None or avoid.blocked_from(target, now + leg, pause) == math.inf:
                    times.append(now + leg + pause)
                    points.append(target)
            return _Piece(np.asarray(times), np.asarray(points))
        return None

    return _walk(lambda: _random_start(bounds, rng, avoid), propose, duration, avoid)


def simulate_pedestrians(
    tracks: Sequence[Track],
    config: PedestriansConfig,
    arena: ArenaConfig,
    times: np.ndarray,
    rngs: Sequence[np.random.Generator],
) -> np.ndarray:
    """Written positions (P, N, 2) [m] at the frame ``times`` (N,) [s] of one pedestrian per random stream.

    The pedestrians are generated in order, each from real ``tracks`` (:func:`chain_segments`; the synthetic
    walker if there are none) and, when ``config.min_separation`` > 0, kept at least that far (centre to
    centre) from the ones before it at every frame. A pedestrian for whom the real segments cannot be made to
    fit falls back to the synthetic walker, with a warning; if that fails too, :class:`ConfigError` names
    ``pedestrians.min_separation``. Paths cover the frames plus 1 s.
    """
    times = np.asarray(times, dtype=float)
    duration = float(times[-1]) + 1.0 if len(times) else 1.0
    clearance = Clearance(config.min_separation, times)
    avoid = clearance if config.min_separation > 0 else None
    people = np.zeros((len(rngs), len(times), 2))
    for index, rng in enumerate(rngs):
        try:
            if tracks:
                try:
                    knots = chain_segments(list(tracks), config, arena, duration, rng, avoid)
                except PlacementError as error:
                    logger.warning(
                        "pedestrian p%d: real segments do not fit (%s); using the synthetic walker", index, error
                    )
                    knots = synthetic_walk(config, arena, duration, rng, avoid)
            else:
                knots = synthetic_walk(config, arena, duration, rng, avoid)
        except PlacementError as error:
            raise ConfigError(
                f"config key 'pedestrians.min_separation': cannot keep {config.count} pedestrians "
                f"{config.min_separation} m apart in the arena ({error}); lower count or min_separation"
            ) from None
        people[index] = clearance.add(*knots)
    return people


def pedestrian_positions(
    knot_times: np.ndarray, knot_points: np.ndarray, times: np.ndarray, smoothing: float = SMOOTHING
) -> np.ndarray:
    """Positions (N, 2) [m] at ``times`` (N,) [s] of the path through knots (M,), (M, 2).

    PCHIP interpolation on a 0.1 s grid, then a Gaussian smoothing of ``smoothing`` [s] standard deviation
    (0 = none), which rounds off the joins between chained segments (a walker cannot change velocity
    instantly) and keeps the path inside any convex region holding the knots (it averages positions). The
    result is interpolated linearly to ``times``; when ``times`` lie on the 0.1 s grid this is exact.
    """
    knot_times = np.asarray(knot_times, dtype=float)
    keep = np.concatenate([[True], np.diff(knot_times) > 1e-9])
    knot_times = knot_times[keep]
    knot_points = np.asarray(knot_points, dtype=float)[keep]
    times = np.asarray(times, dtype=float)
    if len(knot_times) == 1:
        return np.tile(knot_points[0], (len(times), 1))
    interpolator = PchipInterpolator(knot_times, knot_points, axis=0, extrapolate=False)
    end = max(float(knot_times[-1]), float(times.max(initial=0.0)))
    grid = np.arange(0.0, end + _GRID + 1e-9, _GRID)
    path = interpolator(np.clip(grid, knot_times[0], knot_times[-1]))
    if smoothing > 0:
        path = gaussian_filter1d(path, smoothing / _GRID, axis=0, mode="nearest")
    index = np.clip(times / _GRID, 0.0, len(grid) - 1.0)
    low = np.floor(index).astype(int)
    high = np.minimum(low + 1, len(grid) - 1)
    fraction = (index - low)[:, None]
    return path[low] * (1.0 - fraction) + path[high] * fraction
