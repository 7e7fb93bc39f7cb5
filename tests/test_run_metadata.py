"""An output says what wrote it: the MCAP metadata record motlee_graph.run (method, version)."""

from __future__ import annotations

import pytest

from motlee_graph import __version__
from motlee_graph.io import LogWriter, read_log, read_run_metadata
from motlee_graph.replay import replay
from motlee_graph.visualization.plots import run_label


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    from frontends.simulator import simulate

    path = tmp_path_factory.mktemp("meta") / "static.mcap"
    simulate("static", 0, path, duration=3.0)
    return path


def test_input_logs_have_no_run_record(small_log):
    assert read_run_metadata(small_log) == {}


@pytest.mark.parametrize("method", ["none", "graph"])
def test_replay_records_its_method(small_log, tmp_path, method):
    out = tmp_path / "whatever-name.mcap"
    replay(small_log, method, out)
    frames = read_log(small_log).frames
    assert read_run_metadata(out) == {
        "method": method,
        "motlee_graph": __version__,
        "complete": "true",  # written by the close of a run that finished
        "frames": str(len(frames)),
        "last_stamp": f"{frames[-1].stamp:.9f}",
    }
    assert run_label(out) == method  # the legend does not depend on the file name
    assert len(read_log(out).frames) == len(read_log(small_log).frames)  # readers ignore the record


def test_writer_stores_strings(small_log, tmp_path):
    out = tmp_path / "x.mcap"
    scenario = read_log(small_log).scenario
    with LogWriter(out, run={"method": "arun", "seed": 3}) as writer:
        writer.write(scenario)
    assert read_run_metadata(out) == {"method": "arun", "seed": "3", "motlee_graph": __version__}


def test_unreadable_file_is_named(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match=r"bad\.mcap"):
        read_run_metadata(bad)
    with pytest.raises(FileNotFoundError, match=r"missing\.mcap"):
        read_run_metadata(tmp_path / "missing.mcap")
