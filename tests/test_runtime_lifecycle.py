"""The launcher's process lifecycle: SIGTERM reaches every node and leaves no process behind; a node that dies
mid-run is reported by name and exit status, and the others' outputs are still merged, marked incomplete."""

from __future__ import annotations

import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_runtime_launch import MOBILE, processes_mentioning

from motlee_graph.io import read_log, read_run_metadata
from motlee_graph.runtime.excerpt import write_excerpt

TIMEOUT = 120.0


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    directory = tmp_path_factory.mktemp("lifecycle")
    yield directory
    assert processes_mentioning(str(directory)) == [], "a node process was left behind"


def start_launch(log: Path, out: Path, workdir: Path, pace: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "motlee_graph", "launch", str(log), "--output", str(out), "--method", "none"]
    return subprocess.Popen(
        [*command, "--pace", pace, "--workdir", str(workdir), "--timeout", str(TIMEOUT)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def node_pids(workdir: Path, robot: str | None = None) -> list[int]:
    """Node processes of a launch (their command lines name the workdir), optionally of one robot."""
    pids = []
    for pid in processes_mentioning(str(workdir)):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"node" in argv and (robot is None or robot.encode() in argv):
            pids.append(pid)
    return pids


def wait_until(condition, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


def finish(launcher: subprocess.Popen) -> str:
    try:
        _, stderr = launcher.communicate(timeout=TIMEOUT)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    return stderr


def test_sigterm_to_launch_stops_every_node(workspace):
    """Before: the launcher died at once and its nodes (each in its own session) ran on, orphaned."""
    log30 = write_excerpt(MOBILE, workspace / "log30.mcap", 30.0)
    out, workdir = workspace / "terminated.mcap", workspace / "terminated_nodes"
    launcher = start_launch(log30, out, workdir, "1")
    try:
        assert wait_until(lambda: len(node_pids(workdir)) == 3), "the nodes did not start"
        # the team's keys: owner-only files in the run directory, given to each node by path only
        keys = workdir / "keys"
        assert stat.S_IMODE(keys.stat().st_mode) == 0o700
        assert all(stat.S_IMODE(k.stat().st_mode) == 0o600 for k in keys.glob("*.key"))
        for pid in node_pids(workdir):
            argv = Path(f"/proc/{pid}/cmdline").read_bytes()
            assert b"--keys\0" + str(keys).encode() in argv and b"PRIVATE KEY" not in argv
        time.sleep(1.0)
        launcher.send_signal(signal.SIGTERM)
    finally:
        stderr = finish(launcher)
    assert launcher.returncode == 128 + signal.SIGTERM, stderr
    assert stderr.strip().splitlines()[-1] == "motlee-graph launch: interrupted by SIGTERM; every node was stopped"
    assert "Traceback" not in stderr
    assert processes_mentioning(str(workdir)) == []
    assert not out.exists() and not (workdir / "keys").exists()


def test_a_node_killed_mid_run_is_reported_and_the_others_are_merged_incomplete(workspace):
    """Before: the launcher raised a raw traceback at the first dead node, stopped the others and merged
    nothing, although every node's journal was there."""
    log6 = write_excerpt(MOBILE, workspace / "log6.mcap", 6.0)
    out, workdir = workspace / "killed.mcap", workspace / "killed_nodes"
    launcher = start_launch(log6, out, workdir, "2")
    try:
        journal = workdir / "r1.mcap.journal"
        assert wait_until(lambda: journal.exists() and journal.read_text().count("\n") > 20), "r1 did not run"
        (victim,) = node_pids(workdir, "r1")
        subprocess.run(["kill", "-KILL", str(victim)], check=True)
    finally:
        stderr = finish(launcher)
    assert launcher.returncode == 1, stderr
    error = stderr.strip().splitlines()[-1]
    assert error.startswith("motlee-graph launch: error: node r1 (generation 0) exited with signal SIGKILL; ")
    assert f"the other nodes' outputs are merged into {out}, marked incomplete; see {workdir / 'r1.log'}" in error
    assert "Traceback" not in stderr
    assert processes_mentioning(str(workdir)) == []
    assert read_run_metadata(out)["incomplete"] == "r1 (generation 0) exited with signal SIGKILL"
    merged = read_log(out, groundtruth=False)
    assert len(merged.frames) == 60
    with_tracks = {r: sum(r in f.tracks for f in merged.frames) for r in merged.scenario.robots}
    assert with_tracks["r0"] == with_tracks["r2"] == 60
    assert 0 < with_tracks["r1"] < 60  # what r1's journal kept
