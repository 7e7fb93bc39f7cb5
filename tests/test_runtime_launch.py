"""One process per robot over Zenoh on loopback gives what the in-process replay gives.

Each launch starts three ``python -m motlee_graph node`` processes (scouting off, tcp/127.0.0.1 endpoints)
on a short excerpt of the bundled mobile log. The frame deadline is set far above any frame's compute time,
so no deadline expires and the team must compute bit for bit what ``replay(..., serialize=True)`` computes.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motlee_graph.evaluation import evaluate
from motlee_graph.io import read_log
from motlee_graph.replay import replay
from motlee_graph.runtime import launcher
from motlee_graph.runtime.excerpt import write_excerpt
from motlee_graph.runtime.faults import FaultConfig
from motlee_graph.runtime.launcher import LaunchOptions, free_ports, launch
from motlee_graph.runtime.local import run_team

MOBILE = Path(__file__).resolve().parents[1] / "data" / "mobile.mcap"
NO_DEADLINE = {"node": {"frame_deadline": 60.0}}
TIMEOUT = 120.0


def processes_mentioning(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as stream:
                if text.encode() in stream.read():
                    found.append(int(entry))
        except OSError:
            continue
    return found


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    directory = tmp_path_factory.mktemp("launch")
    yield directory
    assert processes_mentioning(str(directory)) == [], "a node process was left behind"


@pytest.fixture(scope="module")
def short_log(workspace):
    return write_excerpt(MOBILE, workspace / "short.mcap", 6.0)


def frames_of(path):
    log = read_log(path, groundtruth=False)
    return log.scenario, log.frames


def assert_same_outputs(expected: Path, actual: Path) -> None:
    scenario, a = frames_of(expected)
    scenario_b, b = frames_of(actual)
    assert scenario == scenario_b and len(a) == len(b)
    for fa, fb in zip(a, b, strict=True):
        assert fa.stamp == fb.stamp
        assert set(fa.odometry) == set(fb.odometry) == set(scenario.robots)
        for robot in scenario.robots:
            ta, tb = fa.tracks[robot].tracks, fb.tracks[robot].tracks
            assert [t.id for t in ta] == [t.id for t in tb], (robot, fa.stamp)
            for x, y in zip(ta, tb, strict=True):
                np.testing.assert_array_equal(x.position, y.position)
                np.testing.assert_array_equal(x.velocity, y.velocity)
                np.testing.assert_array_equal(x.covariance, y.covariance)
        key = lambda m: (m.robot, m.neighbor)  # noqa: E731
        aa, ab = sorted(fa.alignments, key=key), sorted(fb.alignments, key=key)
        assert [key(m) for m in aa] == [key(m) for m in ab], fa.stamp
        for x, y in zip(aa, ab, strict=True):
            assert x.transform == y.transform
            np.testing.assert_array_equal(x.covariance, y.covariance)


@pytest.mark.parametrize("method", ["none", "graph"])
def test_team_of_processes_matches_the_replay(method, short_log, workspace):
    out = workspace / f"team_{method}.mcap"
    result = launch(LaunchOptions(short_log, out, method=method, config=NO_DEADLINE, timeout=TIMEOUT))
    reference = workspace / f"replay_{method}.mcap"
    replay(short_log, method, reference, NO_DEADLINE, serialize=True)
    assert_same_outputs(reference, out)
    assert len(result.nodes) == 3
    for node in result.nodes:
        assert node["frames"] == 60
        assert node["deadline_misses"] == {} and node["late"] == {} and node["transport_rejected"] == {}
        assert node["exchanges_applied"] == {n: 60 for n in ("r0", "r1", "r2") if n != node["robot"]}
        assert all(gaps == [] for gaps in node["link_gaps"].values())
    rates = result.bytes_per_robot_per_second()
    assert set(rates) == {"r0", "r1", "r2"} and all(5_000 < r < 40_000 for r in rates.values())
    assert all(p not in processes_mentioning(str(workspace)) for p in result.pids)
    # the merged output is a spec output that evaluate scores
    scores = evaluate(short_log, out)
    assert scores.frames == 60 and all(r.frames_missing == 0 for r in scores.per_robot)


def test_lossy_team_matches_its_in_process_twin(short_log, workspace):
    """Injected loss is a function of (seed, link, kind, stamp): the networked run loses exactly what the
    in-process twin loses, and computes the same."""
    faults = FaultConfig(drop_probability=0.2, seed=5)
    out = workspace / "lossy.mcap"
    result = launch(LaunchOptions(short_log, out, method="graph", config=NO_DEADLINE, faults=faults, timeout=TIMEOUT))
    twin = run_team(short_log, "graph", workspace / "lossy_twin.mcap", NO_DEADLINE, faults=faults)
    assert_same_outputs(workspace / "lossy_twin.mcap", out)
    lost = {n["robot"]: sum(n["injected_losses"].values()) for n in result.nodes}
    assert lost == twin.lost and all(v > 0 for v in lost.values())
    assert all(n["deadline_misses"] == {} for n in result.nodes)


def test_cli_launch_and_evaluate(short_log, workspace):
    out = workspace / "cli.mcap"
    config = workspace / "no_deadline.yaml"
    config.write_text("node:\n  frame_deadline: 60.0\n")
    command = [sys.executable, "-m", "motlee_graph", "launch", str(short_log), "--transport", "zenoh"]
    run = subprocess.run(
        [*command, "--output", str(out), "--method", "none", "--config", str(config), "--timeout", str(TIMEOUT)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT + 30,
    )
    assert run.returncode == 0, run.stderr
    assert "kB/s sent" in run.stdout and "60/60 frames with tracks" in run.stdout
    scored = subprocess.run(
        [sys.executable, "-m", "motlee_graph", "evaluate", str(short_log), str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert scored.returncode == 0, scored.stderr
    assert '"team"' in scored.stdout


def test_free_ports_are_distinct_bindable_and_below_the_ephemeral_range(tmp_path, monkeypatch):
    """Listening ports come from below the kernel's ephemeral range (outgoing connections take their source
    ports from it), skip ports in use, and fall back to any free port when there is no room below."""
    range_file = tmp_path / "ip_local_port_range"
    range_file.write_text("32768\t60999\n")
    monkeypatch.setattr(launcher, "_EPHEMERAL_RANGE", range_file)
    first = free_ports(3)
    assert len(set(first)) == 3 and all(10000 <= p < 32768 for p in first)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", first[0]))
        held.listen()
        again = free_ports(3)
        assert first[0] not in again and len(set(again)) == 3
        for port in again:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
                sock.bind(("127.0.0.1", port))
    range_file.write_text("1024\t65535\n")  # no room below: the kernel picks
    fallback = free_ports(2)
    assert len(set(fallback)) == 2 and all(p > 0 for p in fallback)
