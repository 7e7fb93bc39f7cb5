"""Scenario families: per-seed draws from documented ranges, shared draws across families, variants, errors,
the pedestrians' speed scale, and the benchmark's log cache."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from frontends.simulator import load_scenario, simulate
from frontends.simulator.benchmark import draw_matrix, generate_logs, select_families
from frontends.simulator.families import Parameter, draw_scenario, family_names, load_family
from frontends.simulator.world import build_world
from motlee_graph.config.loader import ConfigError, to_mapping
from motlee_graph.io import read_log

SEEDS = range(6)


def _value(config, dotted: str):
    node = config
    for part in dotted.split("."):
        node = getattr(node, part)
    return node


def test_builtin_families_are_the_documented_ones():
    assert set(family_names()) == {"static", "mobile", "clutter", "drift", "crowd", "unknown-start"}
    assert load_family("static").labels == ("static/sigma_t=0", "static/sigma_t=1", "static/sigma_t=2")
    assert load_family("unknown-start").labels == ("unknown-start/landmarks", "unknown-start/no-landmarks")


@pytest.mark.parametrize("name", ["static", "mobile", "clutter", "drift", "crowd", "unknown-start"])
def test_every_draw_is_in_its_range_and_set_in_the_scenario(name):
    family = load_family(name)
    variant = next(iter(family.variants), None)
    draws = [draw_scenario(family, seed, variant) for seed in SEEDS]
    for drawn in draws:
        for parameter in family.parameters:
            value = drawn.values[parameter.name]
            assert parameter.low <= value <= parameter.high, (name, parameter.name, value)
            if parameter.integer:
                assert isinstance(value, int)
            if not parameter.scales:
                assert _value(drawn.config, parameter.name) == value
    # Draws are a function of the seed: the same again, and no two seeds alike.
    assert [d.values for d in draws] == [draw_scenario(family, s, variant).values for s in SEEDS]
    assert len({tuple(d.values.values()) for d in draws}) == len(draws)
    assert len({d.digest("v") for d in draws}) == len(draws)


def test_families_change_one_thing_of_mobile_for_the_same_seed():
    for seed in SEEDS:
        mobile = draw_scenario("mobile", seed)
        clutter = draw_scenario("clutter", seed)
        drift = draw_scenario("drift", seed)
        unknown = draw_scenario("unknown-start", seed, "landmarks")
        bare = draw_scenario("unknown-start", seed, "no-landmarks")
        assert 0.3 <= clutter.config.sensor.false_alarm_rate <= 1.0
        assert 0.7 <= clutter.config.sensor.person.detection_probability <= 0.9
        assert clutter.config.sensor.cone == mobile.config.sensor.cone
        assert clutter.config.pedestrians == mobile.config.pedestrians
        assert drift.config.sensor == mobile.config.sensor
        preset = load_scenario("mobile").odometry
        assert 3.0 <= drift.config.odometry.gyro_bias_sigma / preset.gyro_bias_sigma <= 5.0
        factor = drift.values["drift"]
        assert drift.config.odometry.heading_var_per_rad == pytest.approx(preset.heading_var_per_rad * factor**2)
        assert unknown.config.initial_alignment.publish is False
        same = to_mapping(unknown.config)
        same["initial_alignment"]["publish"] = True
        same["name"] = "mobile"
        assert same == to_mapping(mobile.config)
        assert bare.config.cones.count == 0 and unknown.config.cones.count == mobile.config.cones.count


def test_static_variants_differ_only_in_sigma_t_and_have_no_landmarks():
    for seed in SEEDS:
        zero, one, two = (draw_scenario("static", seed, f"sigma_t={s}") for s in (0, 1, 2))
        assert zero.values == one.values == two.values
        assert [d.config.initial_alignment.error_t for d in (zero, one, two)] == [0.0, 1.0, 2.0]
        for drawn in (zero, one, two):
            assert drawn.config.cones.count == 0 and not drawn.config.cones.positions
            assert len(drawn.config.robots) == 4 and drawn.config.pedestrians.count == 5
        a, b = to_mapping(zero.config), to_mapping(two.config)
        for mapping in (a, b):
            mapping.pop("name")
            mapping["initial_alignment"].pop("error_t")
        assert a == b


def test_crowd_is_large():
    for seed in SEEDS:
        config = draw_scenario("crowd", seed).config
        assert len(config.robots) >= 6 and config.pedestrians.count >= 16
        assert (config.arena.width, config.arena.height) == (20.0, 20.0)


def test_integer_draws_reach_both_bounds():
    parameter = Parameter("pedestrians.count", 3, 6, integer=True)
    assert {parameter.draw(seed) for seed in range(200)} == {3, 4, 5, 6}
    uniform = [Parameter("x", 1.0, 2.0).draw(seed) for seed in range(200)]
    assert 1.0 <= min(uniform) < 1.1 and 1.9 < max(uniform) <= 2.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("name: x\nbase: mobile\nwhatever: 1\n", "unknown family key(s) whatever"),
        ("name: x\nbase: mobile\nextends: mobile\n", "exactly one of 'extends'"),
        ("name: x\nbase: mobile\nparameters: {sensor.false_alarm_rate: [1.0, 0.5]}\n", "low <= high"),
        ("name: x\nbase: mobile\nparameters: {pedestrians.count: {range: [1.5, 3], integer: true}}\n", "integer"),
        ("name: x\nbase: mobile\nparameters: {a: {range: [1, 2], scales: {odometry.nope: 1}}}\n", "odometry.nope"),
        ("name: x\nbase: mobile\nparameters: {sensor.person.nope: [1, 2]}\n", "nope"),
        ("name: x\nbase: mobile\nparameters: {sensor.person.detection_probability: [1.5, 2.0]}\n", "seed 3"),
        ("name: x/y\nbase: mobile\n", "without '/'"),
    ],
)
def test_bad_family_files_name_the_key(tmp_path, text, message):
    path = tmp_path / "family.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        # some mistakes show only when a seed is drawn (a missing key to scale, an out-of-range draw)
        draw_scenario(load_family(path), 3)
    assert message in str(error.value)
    assert str(path) in str(error.value) or "family 'x'" in str(error.value)


def test_a_family_cannot_extend_itself(tmp_path):
    (tmp_path / "a.yaml").write_text(f"name: a\nextends: {tmp_path / 'b.yaml'}\n")
    (tmp_path / "b.yaml").write_text(f"name: b\nextends: {tmp_path / 'a.yaml'}\n")
    with pytest.raises(ConfigError, match="extends itself"):
        load_family(tmp_path / "a.yaml")


def test_variants_are_checked():
    with pytest.raises(ConfigError, match="needs a variant"):
        draw_scenario("static", 0)
    with pytest.raises(ConfigError, match="has no variants"):
        draw_scenario("mobile", 0, "sigma_t=0")
    with pytest.raises(ConfigError, match="no variant 'sigma_t=5'"):
        select_families(["static/sigma_t=5"])
    with pytest.raises(ConfigError, match="unknown scenario family 'nope'"):
        select_families(["nope"])
    labels = [(f.name, v) for f, v in select_families(["static", "static/sigma_t=1", "mobile"])]
    assert labels == [("static", "sigma_t=0"), ("static", "sigma_t=1"), ("static", "sigma_t=2"), ("mobile", None)]


def _mean_speed(config, seed: int = 0) -> float:
    people = build_world(config, seed).people
    steps = np.hypot(*np.diff(people, axis=1).transpose(2, 0, 1)) * config.rate_hz
    return float(steps.mean())


def test_speed_scale_speeds_the_real_walkers_up():
    base = to_mapping(load_scenario("mobile"))
    base.pop("base_dir")
    base["duration"] = 40.0
    slow, fast = copy.deepcopy(base), copy.deepcopy(base)
    slow["pedestrians"]["speed_scale"] = 0.7
    fast["pedestrians"]["speed_scale"] = 1.4
    speeds = [_mean_speed(load_scenario(m)) for m in (slow, base, fast)]
    assert speeds[0] < 0.9 * speeds[1] < speeds[1] < speeds[2] / 1.15, speeds
    with pytest.raises(ConfigError, match="speed_scale"):
        fast["pedestrians"]["speed_scale"] = math.inf
        load_scenario(fast)


@pytest.mark.parametrize(
    "label", ["static/sigma_t=2", "mobile", "clutter", "drift", "crowd", "unknown-start/no-landmarks"]
)
def test_every_family_simulates(tmp_path, label):
    (drawn,) = draw_matrix([label], [1], duration=1.0)
    result = simulate(drawn.config, drawn.seed, tmp_path / "log.mcap", validate=True)
    scenario = read_log(tmp_path / "log.mcap").scenario
    assert len(scenario.robots) == len(drawn.config.robots) and result.frames == 10
    assert result.pedestrians == drawn.config.pedestrians.count
    no_landmarks = label.startswith(("static", "unknown-start/no"))
    assert (scenario.landmark_class is None) == no_landmarks
    assert (scenario.initial_alignment is None) == label.startswith("unknown-start")


def test_generated_logs_are_cached_by_content(tmp_path):
    drawn = draw_matrix(["static/sigma_t=0"], [0, 1], duration=1.0)
    first = generate_logs(drawn, tmp_path, jobs=1)
    assert (first.simulated, first.reused) == (2, 0)
    paths = [tmp_path / log.log for log in first.logs]
    assert all(p.parent == tmp_path / "static" / "sigma_t=0" and p.name.startswith("seed-") for p in paths)
    stamps = [p.stat().st_mtime_ns for p in paths]
    again = generate_logs(drawn, tmp_path, jobs=1)
    assert (again.simulated, again.reused) == (0, 2) and again.logs == first.logs
    assert [p.stat().st_mtime_ns for p in paths] == stamps
    assert first.logs[0].params == tuple(sorted((k, float(v)) for k, v in drawn[0].values.items()))
    # Another duration is another log; the stale one of that seed goes, the other seed's stays.
    longer = generate_logs(draw_matrix(["static/sigma_t=0"], [0], duration=2.0), tmp_path, jobs=1)
    assert longer.simulated == 1 and longer.logs[0].log != first.logs[0].log
    assert not paths[0].exists() and paths[1].exists()
    assert not list(tmp_path.rglob("*.partial"))


def test_a_family_of_your_own_names_its_files_relative_to_itself(tmp_path, monkeypatch):
    (tmp_path / "room.yaml").write_text(
        "robots: [{name: a, path: {kind: stationary, pose: [0.0, -4.0, 1.5708]}}, "
        "{name: b, path: {kind: stationary, pose: [0.0, 4.0, -1.5708]}}]\npedestrians: {count: 2}\n"
    )
    (tmp_path / "mine.yaml").write_text(
        "name: mine\nbase: room.yaml\nparameters: {sensor.false_alarm_rate: [0.2, 0.4]}\n"
    )
    (tmp_path / "child.yaml").write_text("name: child\nextends: mine.yaml\nvariants: {one: {pedestrians.count: 1}}\n")
    monkeypatch.chdir(tmp_path.parent)  # not the family's folder
    ((family, variant),) = select_families([str(tmp_path / "child.yaml")])
    drawn = draw_scenario(family, 4, variant)
    assert drawn.label == "child/one" and drawn.config.robot_names == ("a", "b")
    assert drawn.config.pedestrians.count == 1 and 0.2 <= drawn.config.sensor.false_alarm_rate <= 0.4
