"""The simulated world: random streams, robot truth, pedestrians, cones and the initial-alignment belief.

Every random quantity comes from its own stream ``numpy.random.default_rng([seed, STREAM, index])``, so
that, for one seed, changing one part of a scenario (e.g. the initial-alignment error) leaves the draws of
the other parts unchanged.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import gtsam
import numpy as np

from motlee_graph.config.loader import ConfigError

from .config import ConesConfig, InitialAlignmentConfig, ScenarioConfig
from .pedestrians import Track, bundled_trajectory_dir, load_trajectories, simulate_pedestrians
from .robots import path_poses, path_samples
from .rounding import POSITION_DECIMALS, THETA_DECIMALS, round_fixed

__all__ = [
    "STREAM_CONES",
    "STREAM_FAMILY",
    "STREAM_INITIAL_ALIGNMENT",
    "STREAM_ODOMETRY",
    "STREAM_PEDESTRIANS",
    "STREAM_SENSOR",
    "World",
    "build_world",
    "initial_alignment",
    "place_cones",
    "stream",
]

logger = logging.getLogger(__name__)

STREAM_CONES = 1
STREAM_PEDESTRIANS = 2
STREAM_ODOMETRY = 3
STREAM_SENSOR = 4
STREAM_INITIAL_ALIGNMENT = 5
STREAM_FAMILY = 6
"""The parameters a scenario family draws per seed (``families.py``), one stream per parameter name."""


def stream(seed: int, kind: int, index: int = 0) -> np.random.Generator:
    """The independent random stream ``kind`` (one of the ``STREAM_*`` constants) of item ``index``."""
    return np.random.default_rng([int(seed), int(kind), int(index)])


def wrap_round_poses(poses: np.ndarray) -> np.ndarray:
    """(N, 3) poses with positions and wrapped headings ([-pi, pi)) rounded as written (see ``rounding``)."""
    out = np.empty_like(np.asarray(poses, dtype=float))
    out[:, :2] = round_fixed(poses[:, :2], POSITION_DECIMALS)
    out[:, 2] = round_fixed((poses[:, 2] + math.pi) % (2 * math.pi) - math.pi, THETA_DECIMALS)
    return out


def place_cones(config: ConesConfig, scenario: ScenarioConfig, rng: np.random.Generator) -> np.ndarray:
    """Cone positions (C, 2) [m]: the configured ones, then ``count`` random ones (rejection sampling)."""
    given = [np.asarray(p, dtype=float) for p in config.positions]
    x_lo, x_hi, y_lo, y_hi = scenario.arena.bounds
    for index, point in enumerate(given):
        if not (x_lo <= point[0] <= x_hi and y_lo <= point[1] <= y_hi):
            raise ConfigError(f"config key 'cones.positions[{index}]': {point.tolist()} is outside the arena")
    paths = np.concatenate([path_samples(r.path, scenario.duration) for r in scenario.robots])
    x0, x1, y0, y1 = scenario.arena.inner_bounds()
    placed = list(given)
    attempts = 0
    while len(placed) < len(given) + config.count:
        attempts += 1
        if attempts > 20000:
            raise ConfigError(
                f"config key 'cones.count': cannot place {config.count} cones at least {config.min_separation} m "
                f"apart and {config.path_clearance} m from the robot paths; lower count or the distances"
            )
        candidate = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if placed and np.min(np.hypot(*(np.asarray(placed) - candidate).T)) < config.min_separation:
            continue
        if np.min(np.hypot(*(paths - candidate).T)) < config.path_clearance:
            continue
        placed.append(candidate)
    if not placed:
        return np.zeros((0, 2))
    return round_fixed(np.asarray(placed), POSITION_DECIMALS)


def initial_alignment(
    config: InitialAlignmentConfig, starts: np.ndarray, rng: np.random.Generator
) -> list[gtsam.Pose2]:
    """Each robot's belief ``B_i = E_i * T_world_body_i(0)`` (see :class:`InitialAlignmentConfig`).

    Three draws per robot (standard normal for t, uniform for phi, standard normal for theta) are taken
    whatever ``error_t`` is, so that the same seed gives errors in the same directions at every size.
    """
    sigma_theta = math.radians(config.theta_deg_per_m) * config.error_t
    beliefs = []
    for start in starts:
        z_t, u_phi, z_theta = rng.standard_normal(), rng.uniform(), rng.standard_normal()
        t = config.error_t * z_t
        phi = 2 * math.pi * u_phi
        error = gtsam.Pose2(t * math.cos(phi), t * math.sin(phi), sigma_theta * z_theta)
        beliefs.append(error.compose(gtsam.Pose2(*start)))
    return beliefs


def _trajectory_files(scenario: ScenarioConfig) -> list[Path]:
    files = scenario.pedestrians.trajectory_files
    if not files:
        folder = bundled_trajectory_dir()
        found = sorted(folder.glob("*.txt")) if folder.is_dir() else []
        if not found:
            logger.warning("no bundled ETH/UCY excerpt in %s; using the synthetic walker", folder)
        return found
    base = Path(scenario.base_dir) if scenario.base_dir else Path.cwd()
    paths = []
    for index, name in enumerate(files):
        path = Path(name) if Path(name).is_absolute() else base / name
        if not path.exists():
            raise FileNotFoundError(f"config key 'pedestrians.trajectory_files[{index}]': no file {path}")
        paths.append(path)
    return paths


@dataclass(frozen=True)
class World:
    """Everything true about one run, sampled at the N frame times ``times`` [s from the start].

    ``robot_poses`` (R, N, 3): ``T_world_body`` (x, y, theta wrapped), rounded as written;
    ``people`` (P, N, 2) and ``cones`` (C, 2): world positions [m], rounded as written;
    ``pedestrian_source``: ``"eth_ucy"`` or ``"synthetic"``.
    """

    times: np.ndarray = field(repr=False)
    robot_poses: np.ndarray = field(repr=False)
    people: np.ndarray = field(repr=False)
    cones: np.ndarray = field(repr=False)
    pedestrian_source: str = "synthetic"


def _pedestrians(scenario: ScenarioConfig, seed: int, times: np.ndarray) -> tuple[np.ndarray, str]:
    config = scenario.pedestrians
    tracks: list[Track] = []
    source = config.source
    if config.count > 0 and source == "eth_ucy":
        files = _trajectory_files(scenario)
        tracks = load_trajectories(files) if files else []
        if not tracks:
            source = "synthetic"
    if source != "eth_ucy":
        tracks = []
    rngs = [stream(seed, STREAM_PEDESTRIANS, index) for index in range(config.count)]
    people = simulate_pedestrians(tracks, config, scenario.arena, times, rngs)
    return round_fixed(people, POSITION_DECIMALS), source


def build_world(scenario: ScenarioConfig, seed: int) -> World:
    """Sample the truth of ``scenario`` for ``seed``: robots, pedestrians and cones at every frame."""
    times = np.arange(scenario.frame_count) / scenario.rate_hz
    robot_poses = np.stack([wrap_round_poses(path_poses(r.path, times)) for r in scenario.robots])
    x0, x1, y0, y1 = scenario.arena.bounds
    for index in range(len(scenario.robots)):
        xy = robot_poses[index, :, :2]
        if np.any(xy[:, 0] < x0) or np.any(xy[:, 0] > x1) or np.any(xy[:, 1] < y0) or np.any(xy[:, 1] > y1):
            raise ConfigError(f"config key 'robots[{index}].path': the robot leaves the arena")
    people, source = _pedestrians(scenario, seed, times)
    cones = place_cones(scenario.cones, scenario, stream(seed, STREAM_CONES))
    return World(times=times, robot_poses=robot_poses, people=people, cones=cones, pedestrian_source=source)
