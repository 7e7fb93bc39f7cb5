"""Scenario configuration: typed, frozen dataclasses loaded from YAML.

A scenario file is a mapping with the sections below; every key is optional except ``robots``, and unknown
keys or bad values raise :class:`motlee_graph.config.loader.ConfigError` naming the key by its dotted path
(``robots[1].path.radius``). Units are SI (metres, seconds, radians) unless the key says otherwise
(``_deg`` = degrees). The world frame is centred in the arena, x to the east, y to the north.

Example::

    name: my_scenario
    duration: 60.0            # [s]
    rate_hz: 10.0             # [Hz]
    arena: {width: 10.0, height: 10.0}
    robots:
      - {name: r0, path: {kind: stationary, pose: [0.0, -4.5, 1.5708]}}
      - {name: r1, path: {kind: circle, center: [2.0, 1.0], radius: 1.5, speed: 0.4}}
    odometry: {gyro_bias_sigma: 0.001}
    sensor: {person: {fov_half_angle_deg: 70, max_range: 8.0}}
    pedestrians: {count: 4, source: eth_ucy}
    cones: {count: 12}

Per-robot ``odometry`` and ``sensor`` sections are merged key by key over the scenario-wide ones when a
scenario is loaded from a mapping (:func:`scenario_from_mapping`), so a robot only lists what differs.

Built-in presets live in ``presets/*.yaml`` next to this module (see :func:`preset_names`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from motlee_graph.config.loader import ConfigError, from_mapping, load_yaml, require

__all__ = [
    "ArenaConfig",
    "ConeDetectorConfig",
    "ConesConfig",
    "DetectorClassConfig",
    "InitialAlignmentConfig",
    "OdometryConfig",
    "PathConfig",
    "PedestriansConfig",
    "PersonDetectorConfig",
    "RobotConfig",
    "ScenarioConfig",
    "SensorConfig",
    "load_scenario",
    "preset_names",
    "preset_path",
    "scenario_from_mapping",
]


def _finite(value: float) -> bool:
    return math.isfinite(value)


def _point(value: tuple[float, ...], key: str, n: int = 2) -> None:
    require(len(value) == n, key, f"expected {n} numbers, got {len(value)}")
    require(all(_finite(v) for v in value), key, "numbers must be finite")


@dataclass(frozen=True)
class ArenaConfig:
    """The room: a ``width`` x ``height`` rectangle [m] centred on the world origin.

    ``margin`` [m] is how close to a wall pedestrians and random cones may come.
    """

    width: float = 10.0
    height: float = 10.0
    margin: float = 0.5

    def __post_init__(self):
        require(_finite(self.width) and self.width > 0, "width", f"must be > 0, got {self.width}")
        require(_finite(self.height) and self.height > 0, "height", f"must be > 0, got {self.height}")
        require(
            0 <= self.margin < min(self.width, self.height) / 2,
            "margin",
            f"must be >= 0 and less than half the arena's smaller side, got {self.margin}",
        )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the walls."""
        return (-self.width / 2, self.width / 2, -self.height / 2, self.height / 2)

    def inner_bounds(self, extra: float = 0.0) -> tuple[float, float, float, float]:
        """The walls moved inwards by ``margin + extra`` [m]."""
        m = self.margin + extra
        x0, x1, y0, y1 = self.bounds
        return (x0 + m, x1 - m, y0 + m, y1 - m)


@dataclass(frozen=True)
class PathConfig:
    """How a robot moves; the robot drives forwards along its path (heading = direction of travel).

    * ``stationary``: stands at ``pose`` = [x, y, theta] (world frame, [m, m, rad]) for the whole run.
    * ``circle``: drives around ``center`` [m] with ``radius`` [m] at ``speed`` [m/s], counter-clockwise
      unless ``clockwise``; starts at the angle ``phase`` [rad] on the circle (0 = east of the centre).
    * ``waypoints``: drives the polyline ``waypoints`` ([[x, y], ...], at least 2) at ``speed``, turning
      in place at each corner at ``turn_rate`` [rad/s]; with ``loop`` it returns to the first waypoint and
      repeats, otherwise it stops at the last one.
    """

    kind: Literal["stationary", "circle", "waypoints"] = "stationary"
    pose: tuple[float, ...] = (0.0, 0.0, 0.0)
    center: tuple[float, ...] = (0.0, 0.0)
    radius: float = 1.5
    speed: float = 0.4
    clockwise: bool = False
    phase: float = 0.0
    waypoints: tuple[tuple[float, ...], ...] = ()
    turn_rate: float = 0.8
    loop: bool = True

    def __post_init__(self):
        _point(self.pose, "pose", 3)
        _point(self.center, "center", 2)
        require(_finite(self.radius) and self.radius > 0, "radius", f"must be > 0, got {self.radius}")
        require(_finite(self.speed) and self.speed > 0, "speed", f"must be > 0, got {self.speed}")
        require(_finite(self.phase), "phase", "must be finite")
        require(_finite(self.turn_rate) and self.turn_rate > 0, "turn_rate", f"must be > 0, got {self.turn_rate}")
        for index, point in enumerate(self.waypoints):
            _point(point, f"waypoints[{index}]", 2)
        if self.kind == "waypoints":
            require(len(self.waypoints) >= 2, "waypoints", "a waypoint path needs at least 2 points")
            for index in range(1, len(self.waypoints)):
                a, b = self.waypoints[index - 1], self.waypoints[index]
                require(
                    math.hypot(b[0] - a[0], b[1] - a[1]) > 1e-6,
                    f"waypoints[{index}]",
                    "repeats the previous waypoint",
                )


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel/visual odometry drift model (see ``odometry.py`` for the equations).

    The body-frame motion increment of each step (distance ``d`` [m], rotation ``|dtheta|`` [rad]) is
    corrupted by a right perturbation ``n ~ N(0, Q)`` with

        Q = diag(longitudinal_var_per_m * d + translation_var_per_rad * |dtheta|,
                 lateral_var_per_m      * d + translation_var_per_rad * |dtheta|,
                 heading_var_per_rad    * |dtheta| + heading_var_per_m * d)

    (the ``*_per_rad`` translation and ``heading_var_per_m`` terms are the small cross terms), plus a constant
    per-robot gyro bias ``b ~ N(0, gyro_bias_sigma^2)`` [rad/s] that adds ``b * dt`` to the heading
    increment of every step in which the robot moves (the odometry holds still with the robot, so a
    stationary robot does not drift).
    """

    longitudinal_var_per_m: float = 2e-4
    lateral_var_per_m: float = 1e-4
    heading_var_per_rad: float = 1e-3
    heading_var_per_m: float = 1e-5
    translation_var_per_rad: float = 1e-6
    gyro_bias_sigma: float = 0.0

    def __post_init__(self):
        for name in (
            "longitudinal_var_per_m",
            "lateral_var_per_m",
            "heading_var_per_rad",
            "heading_var_per_m",
            "translation_var_per_rad",
            "gyro_bias_sigma",
        ):
            value = getattr(self, name)
            require(_finite(value) and value >= 0, name, f"must be >= 0, got {value}")


@dataclass(frozen=True)
class DetectorClassConfig:
    """The detector for one object class.

    An object is *seen* when its bearing from the camera axis is within ``fov_half_angle_deg``, its range
    is within [``min_range``, ``max_range``] [m] and (with ``occluded_by_people``) no nearer person's disc
    covers its bearing. A seen object is reported with probability ``detection_probability``, at its true
    body-frame position plus zero-mean Gaussian noise with radial sigma ``sigma_radial + sigma_radial_per_m
    * r`` [m] and tangential sigma ``r * sigma_bearing_deg`` (in radians) [m]; the reported covariance is
    exactly that noise's covariance. The detector runs on every ``every_n_frames``-th frame (frames k with
    ``k % every_n_frames == 0``; e.g. 5 = 2 Hz at 10 Hz), as heavier landmark detectors often run slower
    than the frame rate; the camera still *sees* the object in the other frames (``observed_by``).
    """

    fov_half_angle_deg: float = 70.0
    min_range: float = 0.3
    max_range: float = 8.0
    detection_probability: float = 0.9
    sigma_radial: float = 0.05
    sigma_radial_per_m: float = 0.02
    sigma_bearing_deg: float = 1.0
    occluded_by_people: bool = True
    every_n_frames: int = 1

    def __post_init__(self):
        require(self.every_n_frames >= 1, "every_n_frames", f"must be >= 1, got {self.every_n_frames}")
        require(
            0 < self.fov_half_angle_deg <= 180,
            "fov_half_angle_deg",
            f"must be in (0, 180], got {self.fov_half_angle_deg}",
        )
        require(_finite(self.min_range) and self.min_range > 0, "min_range", f"must be > 0, got {self.min_range}")
        require(
            _finite(self.max_range) and self.max_range > self.min_range,
            "max_range",
            f"must be finite and > min_range ({self.min_range}), got {self.max_range}",
        )
        require(
            0 <= self.detection_probability <= 1,
            "detection_probability",
            f"must be in [0, 1], got {self.detection_probability}",
        )
        require(
            _finite(self.sigma_radial) and self.sigma_radial > 0,
            "sigma_radial",
            f"must be > 0, got {self.sigma_radial}",
        )
        require(
            _finite(self.sigma_radial_per_m) and self.sigma_radial_per_m >= 0,
            "sigma_radial_per_m",
            f"must be >= 0, got {self.sigma_radial_per_m}",
        )
        require(
            _finite(self.sigma_bearing_deg) and self.sigma_bearing_deg > 0,
            "sigma_bearing_deg",
            f"must be > 0, got {self.sigma_bearing_deg}",
        )


@dataclass(frozen=True)
class PersonDetectorConfig(DetectorClassConfig):
    """The person detector (class ``person``); defaults suit a wide-angle RGB-D person detector."""


@dataclass(frozen=True)
class ConeDetectorConfig(DetectorClassConfig):
    """The cone detector (class ``cone``): small objects, so a shorter range and no occlusion by default."""

    max_range: float = 7.0
    detection_probability: float = 0.85
    sigma_radial: float = 0.03
    occluded_by_people: bool = False


@dataclass(frozen=True)
class SensorConfig:
    """One robot's camera and detector.

    ``heading_offset_deg`` is the camera axis in the body frame (0 = straight ahead). False alarms are
    Poisson with mean ``false_alarm_rate`` per frame, uniform over the person detector's field of view (area)
    up to its ``max_range``, of class ``person``, with the covariance the noise model gives at their range.
    """

    heading_offset_deg: float = 0.0
    person: PersonDetectorConfig = field(default_factory=PersonDetectorConfig)
    cone: ConeDetectorConfig = field(default_factory=ConeDetectorConfig)
    false_alarm_rate: float = 0.1

    def __post_init__(self):
        require(_finite(self.heading_offset_deg), "heading_offset_deg", "must be finite")
        require(
            _finite(self.false_alarm_rate) and self.false_alarm_rate >= 0,
            "false_alarm_rate",
            f"must be >= 0, got {self.false_alarm_rate}",
        )


@dataclass(frozen=True)
class RobotConfig:
    """One robot. ``name`` defaults to ``r<index>``. ``odometry``/``sensor`` override the scenario-wide
    sections (merged key by key by :func:`scenario_from_mapping`)."""

    path: PathConfig = field(default_factory=PathConfig)
    name: str | None = None
    odometry: OdometryConfig | None = None
    sensor: SensorConfig | None = None

    def __post_init__(self):
        if self.name is not None:
            require(
                bool(self.name) and "/" not in self.name and not self.name.startswith("groundtruth"),
                "name",
                f"must be a non-empty topic-safe name without '/', got {self.name!r}",
            )


@dataclass(frozen=True)
class PedestriansConfig:
    """Simulated pedestrians (class ``person``, ids ``p0``, ``p1``, ...), discs of ``radius`` [m] for occlusion.

    * ``source: eth_ucy`` chains real ETH/UCY trajectory segments (``segment_min_duration`` to
      ``segment_max_duration`` [s] long), each placed in the arena by a rigid transform so that it stays inside
      the margin and starts where the previous one ended. ``trajectory_files`` lists the files to draw from
      (relative paths are relative to the scenario file, or to the working directory); empty = the project's
      bundled excerpt in ``frontends/simulator/eth_ucy/``. If no file can be found the synthetic walker is used, with a
      warning.
      A window in which the person mostly stands still is used only with probability ``pause_probability``.
      ``speed_scale`` plays the real segments back that many times faster (every walking speed times
      ``speed_scale``; 1 = as recorded).
    * ``source: synthetic`` is a smooth random-waypoint walk at ``walk_speed`` = [min, max] [m/s] that pauses
      at a waypoint with probability ``pause_probability`` for ``pause_duration`` = [min, max] [s].

    People keep a personal distance: at every frame, any two pedestrians are at least ``min_separation`` [m]
    apart, centre to centre (0 = pedestrians walk independently and may pass through each other). Pedestrians
    are generated one after another, each placing its segments (or legs) clear of those before it, pausing or
    backing up when nothing fits (see ``pedestrians.py``).
    """

    count: int = 4
    source: Literal["eth_ucy", "synthetic"] = "eth_ucy"
    trajectory_files: tuple[str, ...] = ()
    radius: float = 0.25
    segment_min_duration: float = 4.0
    segment_max_duration: float = 12.0
    walk_speed: tuple[float, ...] = (1.0, 1.4)
    pause_probability: float = 0.15
    pause_duration: tuple[float, ...] = (1.0, 4.0)
    min_separation: float = 0.6
    speed_scale: float = 1.0

    def __post_init__(self):
        require(self.count >= 0, "count", f"must be >= 0, got {self.count}")
        require(
            _finite(self.speed_scale) and 0.25 <= self.speed_scale <= 4.0,
            "speed_scale",
            f"must be in [0.25, 4], got {self.speed_scale}",
        )
        require(_finite(self.radius) and self.radius > 0, "radius", f"must be > 0, got {self.radius}")
        require(
            _finite(self.min_separation) and 0 <= self.min_separation <= 3.0,
            "min_separation",
            f"must be in [0, 3] m, got {self.min_separation}",
        )
        require(
            _finite(self.segment_min_duration) and self.segment_min_duration >= 1.0,
            "segment_min_duration",
            f"must be >= 1 s, got {self.segment_min_duration}",
        )
        require(
            _finite(self.segment_max_duration) and self.segment_max_duration >= self.segment_min_duration,
            "segment_max_duration",
            f"must be >= segment_min_duration ({self.segment_min_duration}), got {self.segment_max_duration}",
        )
        _point(self.walk_speed, "walk_speed", 2)
        require(
            0 < self.walk_speed[0] <= self.walk_speed[1],
            "walk_speed",
            f"must be [min, max] with 0 < min <= max, got {list(self.walk_speed)}",
        )
        require(
            0 <= self.pause_probability <= 1,
            "pause_probability",
            f"must be in [0, 1], got {self.pause_probability}",
        )
        _point(self.pause_duration, "pause_duration", 2)
        require(
            0 <= self.pause_duration[0] <= self.pause_duration[1],
            "pause_duration",
            f"must be [min, max] with 0 <= min <= max, got {list(self.pause_duration)}",
        )


@dataclass(frozen=True)
class ConesConfig:
    """Static cones (class ``cone``, ids ``c0``, ``c1``, ...).

    ``positions`` ([[x, y], ...], world frame [m]) are used as given; then ``count`` more are placed uniformly
    at random (seeded) inside the arena margin, at least ``min_separation`` [m] from each other and
    ``path_clearance`` [m] from every robot path.
    """

    count: int = 0
    positions: tuple[tuple[float, ...], ...] = ()
    min_separation: float = 1.0
    path_clearance: float = 0.5

    def __post_init__(self):
        require(self.count >= 0, "count", f"must be >= 0, got {self.count}")
        for index, point in enumerate(self.positions):
            _point(point, f"positions[{index}]", 2)
        require(self.min_separation >= 0, "min_separation", f"must be >= 0, got {self.min_separation}")
        require(self.path_clearance >= 0, "path_clearance", f"must be >= 0, got {self.path_clearance}")


@dataclass(frozen=True)
class InitialAlignmentConfig:
    """What ``/scenario.initial_alignment`` says.

    With ``publish: false`` it is null (unknown). Otherwise robot i's belief is ``B_i = E_i * T_world_body_i(0)``
    with ``E_i = Pose2(t cos(phi), t sin(phi), theta)``, ``t ~ N(0, error_t^2)`` [m], ``phi ~ U(0, 2 pi)``,
    ``theta ~ N(0, (theta_deg_per_m * error_t)^2)`` [deg] (the MOTLEE paper's perturbation; E_i = identity
    when ``error_t`` is 0). The perturbation has its own random stream, so the rest of the log does not
    depend on it.
    """

    publish: bool = True
    error_t: float = 0.0
    theta_deg_per_m: float = 8.12
    sample: int = 0
    """Which draw of the perturbation (the paper averages 5 samples per error level on one recording)."""

    def __post_init__(self):
        require(_finite(self.error_t) and self.error_t >= 0, "error_t", f"must be >= 0, got {self.error_t}")
        require(
            _finite(self.theta_deg_per_m) and self.theta_deg_per_m >= 0,
            "theta_deg_per_m",
            f"must be >= 0, got {self.theta_deg_per_m}",
        )
        require(
            isinstance(self.sample, int) and not isinstance(self.sample, bool) and self.sample >= 0,
            "sample",
            f"must be a non-negative integer, got {self.sample!r}",
        )


@dataclass(frozen=True)
class ScenarioConfig:
    """A whole scenario.

    Frame k is stamped ``epoch + k / rate_hz`` (Unix seconds) for k = 0 .. round(duration * rate_hz) - 1.
    ``links`` is the undirected communication graph ([[a, b], ...]; null = all-to-all). The log's
    ``/scenario`` has ``object_class: person`` and ``landmark_class: cone`` (null when there are no cones).
    ``base_dir`` is set by :func:`load_scenario` to the scenario file's folder, not by the file itself.
    """

    robots: tuple[RobotConfig, ...] = ()
    name: str = "custom"
    duration: float = 60.0
    rate_hz: float = 10.0
    epoch: float = 1.7e9
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    links: tuple[tuple[str, ...], ...] | None = None
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    pedestrians: PedestriansConfig = field(default_factory=PedestriansConfig)
    cones: ConesConfig = field(default_factory=ConesConfig)
    initial_alignment: InitialAlignmentConfig = field(default_factory=InitialAlignmentConfig)
    base_dir: str | None = None

    def __post_init__(self):
        require(bool(self.name), "name", "must not be empty")
        require(len(self.robots) >= 1, "robots", "a scenario needs at least one robot")
        require(_finite(self.rate_hz) and self.rate_hz > 0, "rate_hz", f"must be > 0, got {self.rate_hz}")
        require(
            _finite(self.duration) and self.duration * self.rate_hz >= 1,
            "duration",
            f"must give at least one frame at rate_hz, got {self.duration}",
        )
        require(_finite(self.epoch) and self.epoch >= 0, "epoch", f"must be >= 0 (Unix seconds), got {self.epoch}")
        names = self.robot_names
        seen: set[str] = set()
        for index, name in enumerate(names):
            require(name not in seen, f"robots[{index}].name", f"robot name {name!r} is used twice")
            seen.add(name)
        if self.links is not None:
            for index, link in enumerate(self.links):
                require(len(link) == 2, f"links[{index}]", f"a link joins 2 robots, got {list(link)}")
                for side, robot in enumerate(link):
                    require(robot in seen, f"links[{index}][{side}]", f"unknown robot {robot!r}; robots: {names}")
                require(link[0] != link[1], f"links[{index}]", "a link must join two different robots")

    @property
    def robot_names(self) -> tuple[str, ...]:
        return tuple(r.name if r.name is not None else f"r{i}" for i, r in enumerate(self.robots))

    @property
    def frame_count(self) -> int:
        return max(1, round(self.duration * self.rate_hz))

    def robot_odometry(self, index: int) -> OdometryConfig:
        return self.robots[index].odometry or self.odometry

    def robot_sensor(self, index: int) -> SensorConfig:
        return self.robots[index].sensor or self.sensor


def _deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def scenario_from_mapping(data: Mapping[str, Any] | None, base_dir: str | Path | None = None) -> ScenarioConfig:
    """Build a :class:`ScenarioConfig` from plain data (e.g. parsed YAML).

    Per-robot ``odometry``/``sensor`` mappings are merged over the scenario-wide sections first. ``base_dir``
    is where relative ``pedestrians.trajectory_files`` are looked up.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"config key '<root>': a scenario is a mapping, got {type(data).__name__}")
    data = dict(data)
    if "base_dir" in data:
        raise ConfigError("unknown config key(s) base_dir; it is set from the scenario file's location")
    robots = data.get("robots")
    if isinstance(robots, list | tuple):
        merged_robots = []
        for robot in robots:
            if isinstance(robot, Mapping):
                robot = dict(robot)
                for section in ("odometry", "sensor"):
                    if isinstance(robot.get(section), Mapping):
                        shared = data.get(section) or {}
                        if isinstance(shared, Mapping):
                            robot[section] = _deep_merge(shared, robot[section])
            merged_robots.append(robot)
        data["robots"] = merged_robots
    if base_dir is not None:
        data["base_dir"] = str(base_dir)
    return from_mapping(ScenarioConfig, data)


def preset_names() -> tuple[str, ...]:
    """Names of the built-in presets (``presets/<name>.yaml``)."""
    folder = resources.files(__package__).joinpath("presets")
    return tuple(sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml")))


def preset_path(name: str) -> Path:
    """Path of a built-in preset's YAML file."""
    if name not in preset_names():
        raise ConfigError(f"unknown scenario preset {name!r}; presets: {', '.join(preset_names())}")
    return Path(str(resources.files(__package__).joinpath("presets", f"{name}.yaml")))


def load_scenario(scenario: str | Path | Mapping[str, Any] | ScenarioConfig) -> ScenarioConfig:
    """A scenario from a preset name (``mobile``, ``static``), a YAML file path, a mapping or a config."""
    if isinstance(scenario, ScenarioConfig):
        return scenario
    if isinstance(scenario, Mapping):
        return scenario_from_mapping(scenario)
    text = str(scenario)
    if isinstance(scenario, str) and text in preset_names():
        path = preset_path(text)
        return scenario_from_mapping(load_yaml(path), base_dir=None)
    path = Path(text)
    if not path.exists():
        raise FileNotFoundError(f"scenario {text!r} is neither a preset ({', '.join(preset_names())}) nor a file")
    try:
        return scenario_from_mapping(load_yaml(path), base_dir=path.resolve().parent)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
