"""Issue 25, the file half: nothing a file can hold brings a run down with a traceback, and nothing is lost.

One test (or a few) per case of the issue's "Why" list that a file can cause. They use only interfaces that
existed before the fix, so each also runs against the old code, where it fails:

* ``--output`` equal to the input (also through a link) overwrote the log;
* a failed replay left a valid-looking, truncated output, which ``evaluate`` scored with exit 0;
* a corrupt zstd chunk (also with ``--lenient``), JSON nested 100,000 deep, a directory as LOG, ``--output``
  or ``--config`` gave raw tracebacks;
* ``1e300`` passed with overflow warnings, ``.inf`` was accepted in the config;
* a robot without odometry reported tracks built from its neighbours.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os

import pytest
from conftest import BASE_STAMP, RATE_HZ
from mcap.reader import make_reader

from motlee_graph.cli import main
from motlee_graph.config import ConfigError, load_config
from motlee_graph.evaluation import evaluate
from motlee_graph.io import Detections, LogFormatError, LogReader, LogWriter, Odometry, encode, read_log
from motlee_graph.replay import replay
from motlee_graph.team import Team

T1 = BASE_STAMP + 1 / RATE_HZ


@pytest.fixture(autouse=True)
def builtin_cli(monkeypatch):
    """The CLI without front-end commands (their registration is not what these tests are about)."""
    monkeypatch.setattr("motlee_graph.cli.entry_points", lambda group: [])


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """Three seconds (30 frames) of the simulated static scenario, four robots, with ground truth."""
    from frontends.simulator import simulate

    path = tmp_path_factory.mktemp("issue25") / "static.mcap"
    simulate("static", 0, path, duration=3.0)
    return path


def digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def one_line_error(capsys, command: str) -> str:
    """The CLI's stderr, checked to be exactly one error line of ``command`` (no traceback)."""
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"motlee-graph {command}: error: "), lines[0]
    return lines[0]


# ------------------------------------------------------------------------------------ output over input


@pytest.mark.parametrize("how", ["same path", "symlink", "hardlink"])
def test_replay_refuses_to_write_over_its_input(small_log, tmp_path, how):
    log = tmp_path / "log.mcap"
    log.write_bytes(small_log.read_bytes())
    before = digest(log)
    out = {"same path": log, "symlink": tmp_path / "link.mcap", "hardlink": tmp_path / "hard.mcap"}[how]
    if how == "symlink":
        out.symlink_to(log)
    elif how == "hardlink":
        os.link(log, out)
    with pytest.raises(ValueError, match="is the input"):
        replay(log, "none", out)
    assert digest(log) == before and read_log(log).has_groundtruth


def test_cli_refuses_output_equal_to_input_in_one_line(small_log, tmp_path, capsys):
    log = tmp_path / "log.mcap"
    log.write_bytes(small_log.read_bytes())
    before = digest(log)
    assert main(["replay", str(log), "--method", "none", "--output", str(log), "--quiet"]) == 1
    line = one_line_error(capsys, "replay")
    assert "is the input" in line and str(log) in line
    assert digest(log) == before


def test_replay_refuses_to_write_its_config_over_the_config_it_reads(small_log, tmp_path):
    out = tmp_path / "run.mcap"
    config = tmp_path / "run.config.yaml"  # what replay writes beside run.mcap
    config.write_text("tracker: {kappa: 30}\n")
    with pytest.raises(ValueError, match="is the input"):
        replay(small_log, "none", out, config)
    assert config.read_text() == "tracker: {kappa: 30}\n" and not out.exists()


def test_compare_refuses_a_report_over_a_log_before_running(small_log, tmp_path, capsys):
    log = tmp_path / "log.mcap"
    log.write_bytes(small_log.read_bytes())
    before = digest(log)
    assert main(["compare", str(log), "--methods", "none", "--markdown", str(log), "--quiet", "--jobs", "1"]) == 1
    assert "is the input" in capsys.readouterr().err
    assert digest(log) == before


# ------------------------------------------------------------------------------------ failed runs


def _fail_at_frame(monkeypatch, frame: int) -> None:
    step, calls = Team.step, [0]

    def failing_step(self, data):
        calls[0] += 1
        if calls[0] == frame:
            raise RuntimeError("robot fell over")
        return step(self, data)

    monkeypatch.setattr(Team, "step", failing_step)


def test_a_failed_replay_leaves_no_output(small_log, tmp_path, monkeypatch):
    _fail_at_frame(monkeypatch, 10)
    out = tmp_path / "out.mcap"
    with pytest.raises(RuntimeError, match="fell over"):
        replay(small_log, "none", out)
    assert list(tmp_path.iterdir()) == []  # no OUT, no OUT.config.yaml, no partial file


def test_a_failed_replay_keeps_the_previous_output(small_log, tmp_path, monkeypatch):
    out = tmp_path / "out.mcap"
    replay(small_log, "none", out)
    before = {p.name: digest(p) for p in tmp_path.iterdir()}
    _fail_at_frame(monkeypatch, 10)
    with pytest.raises(RuntimeError, match="fell over"):
        replay(small_log, "graph", out)
    assert {p.name: digest(p) for p in tmp_path.iterdir()} == before


def test_a_failed_log_writer_leaves_nothing(small_log, tmp_path):
    out = tmp_path / "copy.mcap"
    reader = LogReader(small_log)
    with pytest.raises(KeyError), LogWriter(out) as writer:
        writer.write(reader.scenario)
        for message in reader:
            writer.write(message)
            raise KeyError("stop")
    assert list(tmp_path.iterdir()) == []


def _truncated_output(small_log, tmp_path, frames: int):
    """What a failed replay of an older version left: a closed, valid output of the first ``frames`` frames."""
    full = tmp_path / "full.mcap"
    replay(small_log, "none", full)
    last = read_log(full).frames[frames - 1].stamp
    reader = LogReader(full)
    out = tmp_path / "truncated.mcap"
    with LogWriter(out, run={"method": "none"}) as writer:
        writer.write(reader.scenario)
        for message in reader:
            if message.stamp > last + 1e-3:
                break
            writer.write(message)
    return out


def test_evaluate_refuses_an_output_that_stops_early(small_log, tmp_path):
    out = _truncated_output(small_log, tmp_path, 12)
    with pytest.raises(ValueError, match="stopped early") as info:
        evaluate(small_log, out)
    assert "18 LOG frame(s)" in str(info.value)


def test_evaluate_cli_refuses_it_in_one_line(small_log, tmp_path, capsys):
    out = _truncated_output(small_log, tmp_path, 12)
    assert main(["evaluate", str(small_log), str(out)]) == 1
    assert "does not cover" in one_line_error(capsys, "evaluate")


def test_evaluate_scores_an_output_without_a_run_record_that_covers_the_log(small_log, tmp_path):
    """An outside tool's output (no run record at all) that covers every frame is scored as before."""
    full = tmp_path / "full.mcap"
    replay(small_log, "none", full)
    reader = LogReader(full)
    plain = tmp_path / "plain.mcap"
    with LogWriter(plain) as writer:
        writer.write(reader.scenario)
        for message in reader:
            writer.write(message)
    assert evaluate(small_log, plain).team.mota == evaluate(small_log, full).team.mota


# ------------------------------------------------------------------------------------ damaged files


def _damaged_chunk(raw_log, tmp_path, compression: str):
    """A valid log rewritten with ``compression``, then 16 bytes in the middle of its chunk flipped."""
    source = LogReader(raw_log(frames=20).write())
    path = tmp_path / f"{compression}.mcap"
    with LogWriter(path, compression=compression) as writer:
        writer.write(source.scenario)
        for message in source:
            writer.write(message)
    with open(path, "rb") as stream:
        (chunk,) = make_reader(stream).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 16] = bytes(b ^ 0xFF for b in data[middle : middle + 16])
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("lenient", [False, True])
def test_a_corrupt_chunk_is_a_log_format_error(raw_log, tmp_path, compression, lenient):
    path = _damaged_chunk(raw_log, tmp_path, compression)
    with pytest.raises(LogFormatError, match="not a readable MCAP file") as info:
        read_log(path, lenient=lenient)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("lenient", [[], ["--lenient"]])
def test_cli_reports_a_corrupt_zstd_chunk_in_one_line(raw_log, tmp_path, capsys, lenient):
    path = _damaged_chunk(raw_log, tmp_path, "zstd")
    out = tmp_path / "out.mcap"
    assert main(["replay", str(path), "--output", str(out), "--quiet", *lenient]) == 1
    assert "ZstdError" in one_line_error(capsys, "replay")
    assert not out.exists()


def _deep(depth: int) -> bytes:
    return b"[" * depth + b"]" * depth


def test_json_nested_100000_deep_is_a_log_format_error(raw_log):
    log = raw_log()
    record = log.find("/bravo/detections", 1)
    record.data = json.dumps(record.data).encode()[:-1] + b', "extra": ' + _deep(100_000) + b"}"
    path = log.write()
    with pytest.raises(LogFormatError) as info:
        read_log(path)
    assert (info.value.topic, info.value.field) == ("/bravo/detections", "<json>")
    assert "nested too deeply" in info.value.reason
    lenient = read_log(path, lenient=True)  # skipped and counted, like any other bad message
    assert len(lenient.rejections) == 1 and "bravo" not in lenient.frames[1].detections


def test_a_scenario_nested_100000_deep_is_a_log_format_error(raw_log):
    log = raw_log()
    log.find("/scenario").data = _deep(100_000)
    with pytest.raises(LogFormatError, match="nested too deeply"):
        read_log(log.write(), lenient=True)


@pytest.mark.parametrize("command", ["replay", "info", "evaluate"])
def test_a_directory_as_log_is_one_line(tmp_path, capsys, command):
    args = {"replay": ["--output", str(tmp_path / "o.mcap")], "info": [], "evaluate": [str(tmp_path / "o.mcap")]}
    assert main([command, str(tmp_path), *args[command]]) == 1
    assert "is a directory" in one_line_error(capsys, command)


def test_a_directory_as_output_is_one_line(small_log, tmp_path, capsys):
    assert main(["replay", str(small_log), "--output", str(tmp_path), "--quiet"]) == 1
    assert "is a directory" in one_line_error(capsys, "replay")


def test_a_directory_as_config_is_one_line(small_log, tmp_path, capsys):
    out = tmp_path / "out.mcap"
    assert main(["replay", str(small_log), "--output", str(out), "--config", str(tmp_path), "--quiet"]) == 1
    assert "is a directory" in one_line_error(capsys, "replay")
    assert not out.exists()


# ------------------------------------------------------------------------------------ values out of range


@pytest.mark.parametrize("value", [1e300, -1e300, 1e13, 10**400], ids=["1e300", "-1e300", "1e13", "int 10**400"])
def test_huge_numbers_in_a_log_are_rejected_with_the_field(raw_log, value):
    log = raw_log()
    log.find("/alpha/detections", 1).data["detections"][0]["position"][0] = value
    with pytest.raises(LogFormatError) as info:
        read_log(log.write())
    assert (info.value.topic, info.value.field) == ("/alpha/detections", "detections[0].position[0]")
    assert info.value.stamp == pytest.approx(T1, abs=1e-3) and "1e+12" in info.value.reason


def test_numbers_up_to_the_bound_are_read(raw_log):
    log = raw_log()
    log.find("/alpha/detections", 1).data["detections"][0]["position"] = [1e12, -1e12]
    assert read_log(log.write()).frames[1].detections["alpha"].detections[0].position.tolist() == [1e12, -1e12]


def test_replay_of_a_log_with_1e300_stops_before_any_maths(raw_log, tmp_path, capsys, recwarn):
    log = raw_log()
    for record in log.records:
        if record.topic.endswith("/detections"):
            for detection in record.data["detections"]:
                detection["position"] = [1e300, 1e300]
    out = tmp_path / "out.mcap"
    assert main(["replay", str(log.write()), "--output", str(out), "--quiet"]) == 1
    assert "detections[0].position[0]" in one_line_error(capsys, "replay")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]  # no overflow warnings
    assert not out.exists()


@pytest.mark.parametrize("text", [".inf", "-.inf", ".nan", ".NaN", "1.0e+300", "1.0e+13"])
def test_non_finite_and_huge_config_numbers_are_rejected(tmp_path, text):
    path = tmp_path / "config.yaml"
    path.write_text(f"tracker:\n  merge_distance: {text}\n")
    with pytest.raises(ConfigError, match=r"tracker\.merge_distance"):
        load_config(path)


@pytest.mark.parametrize("digits", [23, 400])
def test_a_huge_config_integer_is_rejected(tmp_path, digits):
    path = tmp_path / "config.yaml"
    path.write_text(f"tracker:\n  confirm_hits: 1{'0' * digits}\n  merge_distance: 1{'0' * digits}\n")
    with pytest.raises(ConfigError, match=r"tracker\.(confirm_hits|merge_distance)"):
        load_config(path)


# ------------------------------------------------------------------------------------ robot without odometry


def _rewritten(source, target, keep, scenario=None):
    """``source``'s odometry and detections that ``keep`` accepts, under ``scenario`` (default: the same)."""
    reader = LogReader(source, groundtruth=False)
    with LogWriter(target) as writer:
        writer.write(scenario or reader.scenario)
        for message in reader:
            if isinstance(message, Odometry | Detections) and keep(message):
                writer.write(message)
    return target


def _not_r3_odometry(message) -> bool:
    return not (message.robot == "r3" and isinstance(message, Odometry))


def test_a_robot_without_odometry_reports_nothing_and_says_so_once(small_log, tmp_path, caplog):
    log = _rewritten(small_log, tmp_path / "no_r3_odometry.mcap", _not_r3_odometry)
    out = tmp_path / "out.mcap"
    with caplog.at_level(logging.WARNING, logger="motlee_graph.robot"):
        result = replay(log, "graph", out)
    frames = read_log(out).frames
    assert len(frames) == 30
    assert all("r3" not in f.tracks for f in frames)  # the old code reported 30 frames of tracks
    assert not [a for f in frames for a in f.alignments if a.robot == "r3"]
    said = [r.getMessage() for r in caplog.records if r.getMessage().startswith("r3:")]
    assert len(said) == 1 and "no odometry" in said[0]
    assert result.frames_without_odometry == {"r3": 30}


def test_its_neighbours_track_as_if_it_were_not_there(small_log, tmp_path):
    """r0..r2 report exactly the tracks they report in a team without r3: a robot without odometry sends
    them nothing (the old code relayed their own tracks back to them from a frame it had made up)."""
    without_odometry = _rewritten(small_log, tmp_path / "a.mcap", _not_r3_odometry)
    scenario = LogReader(small_log).scenario
    three = dataclasses.replace(
        scenario,
        robots=("r0", "r1", "r2"),
        initial_alignment={k: v for k, v in scenario.initial_alignment.items() if k != "r3"},
    )
    absent = _rewritten(small_log, tmp_path / "b.mcap", lambda m: m.robot != "r3", three)
    replay(without_odometry, "graph", tmp_path / "out_a.mcap")
    replay(absent, "graph", tmp_path / "out_b.mcap")
    a, b = read_log(tmp_path / "out_a.mcap").frames, read_log(tmp_path / "out_b.mcap").frames
    for robot in ("r0", "r1", "r2"):
        tracks_a = [encode(f.tracks[robot]) for f in a]
        assert sum(len(t["tracks"]) for t in tracks_a) > 0
        assert tracks_a == [encode(f.tracks[robot]) for f in b], robot
