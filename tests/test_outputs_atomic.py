"""The pieces behind atomic outputs (motlee_graph.outputs, the writers' abort, the run record's completion) and
``evaluate``'s use of the record. The user-visible cases of issue 25 are in test_issue25_files.py."""

from __future__ import annotations

import os
import stat

import pytest

from motlee_graph.evaluation import IncompleteOutputError, evaluate
from motlee_graph.io import LogReader, LogWriter, read_log, read_run_metadata
from motlee_graph.io.frames import FrameWriter, config_path, journal_path
from motlee_graph.outputs import PARTIAL_SUFFIX, AtomicFile, OutputError, atomic_open, check_outputs, write_text
from motlee_graph.replay import replay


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


# ---------------------------------------------------------------------------------------------- paths


def test_outputs_must_differ_from_each_other(tmp_path):
    with pytest.raises(OutputError, match="are the same file"):
        check_outputs([tmp_path / "a.png", tmp_path / "." / "a.png"])


def test_a_directory_is_not_an_output_nor_is_a_path_inside_a_file(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_outputs([tmp_path])
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file, not a directory"):
        check_outputs([tmp_path / "file" / "out.mcap"])


def test_outputs_that_are_not_inputs_pass(tmp_path):
    (tmp_path / "in.mcap").write_text("x")
    check_outputs([tmp_path / "out.mcap", None, tmp_path / "new" / "out.mcap"], [tmp_path / "in.mcap", None])


# ---------------------------------------------------------------------------------------------- AtomicFile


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


def test_abort_removes_the_partial_and_keeps_the_old_file(tmp_path):
    target = tmp_path / "figure.png"
    target.write_bytes(b"old")
    with pytest.raises(ZeroDivisionError), atomic_open(target, "wb") as stream:
        stream.write(b"new, half")
        raise ZeroDivisionError("fails half-way")
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_write_text_replaces_through_a_symlink_target(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_an_aborted_frame_writer_keeps_only_its_journal(small_log, tmp_path):
    out = tmp_path / "node.mcap"
    log = read_log(small_log, groundtruth=False)
    writer = FrameWriter(out, log.scenario, config={"a": 1}, journal=True)
    writer.write_frame(log.frames[0].odometry.values(), [])
    writer.abort()
    assert sorted(p.name for p in tmp_path.iterdir()) == [journal_path(out).name]
    assert len(journal_path(out).read_text().splitlines()) == 1 + len(log.scenario.robots)


def test_a_closed_frame_writer_records_completion(small_log, tmp_path):
    out = tmp_path / "two.mcap"
    log = read_log(small_log, groundtruth=False)
    with FrameWriter(out, log.scenario, config={"a": 1}, run={"method": "x"}) as writer:
        for frame in log.frames[:2]:
            writer.write_frame(frame.odometry.values(), [])
    record = read_run_metadata(out)
    assert record["complete"] == "true" and record["frames"] == "2" and record["method"] == "x"
    assert float(record["last_stamp"]) == pytest.approx(log.frames[1].stamp, abs=1e-6)
    assert config_path(out).read_text() == "{a: 1}\n"  # flow style, as dump_yaml writes it


# ---------------------------------------------------------------------------------------------- evaluate


def _copy(source, target, run=None, end=None):
    """The output ``source`` as ``target``, with run record ``run`` and ``end`` added at the close."""
    reader = LogReader(source)
    writer = LogWriter(target, run=run)
    writer.write(reader.scenario)
    for message in reader:
        writer.write(message)
    writer.close(run=end)
    return target


def test_evaluate_refuses_a_record_that_says_incomplete(small_log, full_output, tmp_path):
    last = f"{read_log(small_log).frames[-1].stamp:.9f}"
    marked = _copy(full_output, tmp_path / "marked.mcap", end={"complete": "false", "incomplete": "r2 died"})
    with pytest.raises(IncompleteOutputError, match="r2 died"):
        evaluate(small_log, marked)
    lying = _copy(full_output, tmp_path / "lying.mcap", end={"complete": "true", "last_stamp": "1700000000.5"})
    with pytest.raises(IncompleteOutputError, match="run record ends at stamp"):
        evaluate(small_log, lying)
    honest = _copy(full_output, tmp_path / "honest.mcap", end={"complete": "true", "last_stamp": last})
    assert evaluate(small_log, honest).frames == 30
