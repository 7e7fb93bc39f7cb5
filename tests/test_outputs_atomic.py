"""Outputs are atomic and never overwrite inputs (issue 25): every output is renamed into place when complete,
a failed run leaves nothing that looks like an output, an output path that is an input is refused, and
``evaluate`` refuses an output that does not cover its log."""

from __future__ import annotations

import hashlib
import os
import stat

import pytest

from motlee_graph.cli import main
from motlee_graph.evaluation import IncompleteOutputError, evaluate
from motlee_graph.io import LogReader, LogWriter, read_log, read_run_metadata
from motlee_graph.io.frames import FrameWriter, config_path, journal_path
from motlee_graph.outputs import PARTIAL_SUFFIX, AtomicFile, OutputError, check_outputs, write_text
from motlee_graph.replay import replay
from motlee_graph.team import Team


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    from frontends.simulator import simulate

    path = tmp_path_factory.mktemp("atomic") / "static.mcap"
    simulate("static", 0, path, duration=3.0)
    return path


@pytest.fixture(scope="module")
def full_output(small_log, tmp_path_factory):
    out = tmp_path_factory.mktemp("atomic-out") / "none.mcap"
    replay(small_log, "none", out)
    return out


def digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.fixture(autouse=True)
def builtin_cli(monkeypatch):
    monkeypatch.setattr("motlee_graph.cli.entry_points", lambda group: [])


# ---------------------------------------------------------------------------------------------- inputs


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
    with pytest.raises(OutputError, match="is the input"):
        replay(log, "none", out)
    assert digest(log) == before
    assert len(read_log(log).frames) == 30  # detections and ground truth are still there


def test_cli_refuses_output_equal_to_input_with_one_line(small_log, tmp_path, capsys):
    log = tmp_path / "log.mcap"
    log.write_bytes(small_log.read_bytes())
    before = digest(log)
    assert main(["replay", str(log), "--method", "none", "--output", str(log), "--quiet"]) == 1
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "is the input" in error and str(log) in error
    assert digest(log) == before


def test_replay_refuses_a_config_beside_the_output_that_is_its_config(small_log, tmp_path):
    out = tmp_path / "run.mcap"
    config = config_path(out)
    config.write_text("tracker: {kappa: 30}\n")
    with pytest.raises(OutputError, match="is the input"):
        replay(small_log, "none", out, config)
    assert config.read_text() == "tracker: {kappa: 30}\n"
    assert not out.exists()


def test_outputs_must_differ_from_each_other(tmp_path):
    with pytest.raises(OutputError, match="are the same file"):
        check_outputs([tmp_path / "a.png", tmp_path / "." / "a.png"])


def test_a_directory_is_not_an_output(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_outputs([tmp_path])


def test_compare_refuses_a_report_over_a_log_before_running(small_log, tmp_path, capsys):
    log = tmp_path / "log.mcap"
    log.write_bytes(small_log.read_bytes())
    before = digest(log)
    assert main(["compare", str(log), "--methods", "none", "--markdown", str(log), "--quiet", "--jobs", "1"]) == 1
    assert "is the input" in capsys.readouterr().err
    assert digest(log) == before


# ---------------------------------------------------------------------------------------------- failures


def test_a_failed_replay_leaves_no_output_and_keeps_the_old_one(small_log, tmp_path, monkeypatch):
    out = tmp_path / "out.mcap"
    replay(small_log, "none", out)
    old_output, old_config = digest(out), digest(config_path(out))
    step = Team.step
    calls = [0]

    def failing_step(self, frame):
        calls[0] += 1
        if calls[0] == 10:
            raise RuntimeError("robot fell over")
        return step(self, frame)

    monkeypatch.setattr(Team, "step", failing_step)
    with pytest.raises(RuntimeError, match="fell over"):
        replay(small_log, "graph", out)
    assert digest(out) == old_output and digest(config_path(out)) == old_config
    assert read_run_metadata(out)["method"] == "none"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.config.yaml", "out.mcap"]  # no partial files

    fresh = tmp_path / "fresh.mcap"
    calls[0] = 0
    with pytest.raises(RuntimeError):
        replay(small_log, "none", fresh)
    assert not fresh.exists() and not config_path(fresh).exists()


def test_a_failed_log_writer_leaves_nothing(small_log, tmp_path):
    out = tmp_path / "copy.mcap"
    reader = LogReader(small_log)
    with pytest.raises(KeyError), LogWriter(out) as writer:
        writer.write(reader.scenario)
        for message in reader:
            writer.write(message)
            raise KeyError("stop")
    assert list(tmp_path.iterdir()) == []


def test_an_aborted_frame_writer_keeps_only_its_journal(small_log, tmp_path):
    out = tmp_path / "node.mcap"
    log = read_log(small_log, groundtruth=False)
    writer = FrameWriter(out, log.scenario, config={"a": 1}, journal=True)
    writer.write_frame(log.frames[0].odometry.values(), [])
    writer.abort()
    assert sorted(p.name for p in tmp_path.iterdir()) == [journal_path(out).name]
    assert len(journal_path(out).read_text().splitlines()) == 1 + len(log.scenario.robots)


def test_partial_file_is_named_and_gets_the_usual_permissions(tmp_path):
    target = tmp_path / "report.md"
    file = AtomicFile(target)
    assert file.partial.parent == tmp_path and file.partial.name.startswith("report.md.")
    assert file.partial.name.endswith(PARTIAL_SUFFIX) and not target.exists()
    file.stream.write(b"done\n")
    file.commit()
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert target.read_text() == "done\n" and list(tmp_path.iterdir()) == [target]


def test_write_text_replaces_through_a_symlink_target(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


# ---------------------------------------------------------------------------------------------- evaluate


def _prefix(source, target, frames: int, run=None, end=None):
    """The first ``frames`` frames of the output ``source`` as ``target``, with run record ``run``."""
    reader = LogReader(source)
    log = read_log(source)
    last = log.frames[frames - 1].stamp
    writer = LogWriter(target, run=run)
    writer.write(reader.scenario)
    for message in reader:
        if message.stamp > last + 1e-3:
            break
        writer.write(message)
    writer.close(run=end)
    return target


def test_evaluate_scores_a_complete_output(small_log, full_output):
    assert read_run_metadata(full_output)["complete"] == "true"
    result = evaluate(small_log, full_output)
    assert result.frames == 30 and result.team.frames_missing == 0


def test_evaluate_refuses_an_output_that_stops_early(small_log, full_output, tmp_path):
    # as an older version left it: a closed, valid file with the run record but no completion
    old = _prefix(full_output, tmp_path / "old.mcap", 12, run={"method": "none"})
    with pytest.raises(IncompleteOutputError, match=r"stopped early") as info:
        evaluate(small_log, old)
    assert "18 LOG frame(s)" in str(info.value) and "did not record completion" in str(info.value)


def test_evaluate_cli_refuses_it_with_one_line(small_log, full_output, tmp_path, capsys):
    old = _prefix(full_output, tmp_path / "old.mcap", 12, run={"method": "none"})
    assert main(["evaluate", str(small_log), str(old)]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.strip().count("\n") == 0
    assert "does not cover" in captured.err


def test_evaluate_refuses_a_record_that_says_incomplete_or_ends_early(small_log, full_output, tmp_path):
    frames = read_log(small_log).frames
    end = {"complete": "false", "incomplete": "robot r2 died", "last_stamp": f"{frames[-1].stamp:.9f}"}
    marked = _prefix(full_output, tmp_path / "marked.mcap", 30, end=end)
    with pytest.raises(IncompleteOutputError, match="robot r2 died"):
        evaluate(small_log, marked)
    early = {"complete": "true", "last_stamp": f"{frames[20].stamp:.9f}"}
    lying = _prefix(full_output, tmp_path / "lying.mcap", 30, end=early)
    with pytest.raises(IncompleteOutputError, match="run record ends at stamp"):
        evaluate(small_log, lying)


def test_evaluate_scores_a_full_output_without_any_record(small_log, full_output, tmp_path):
    # an outside tool's output (no run record at all) that covers the log is scored as before
    plain = _prefix(full_output, tmp_path / "plain.mcap", 30)
    assert read_run_metadata(plain) == {}
    assert evaluate(small_log, plain).team.mota == evaluate(small_log, full_output).team.mota
