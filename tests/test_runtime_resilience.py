"""Faults survived by a team of robot processes on loopback: late messages, a crash and restart, a partition
that heals, bad peers, and cleanup of every child process on errors, timeouts and Ctrl-C."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_runtime_launch import MOBILE, NO_DEADLINE, assert_same_outputs, processes_mentioning

from motlee_graph.io import Scenario, read_log
from motlee_graph.replay import replay
from motlee_graph.runtime.excerpt import write_excerpt
from motlee_graph.runtime.faults import FaultConfig, Partition
from motlee_graph.runtime.launcher import CrashPlan, LaunchError, LaunchOptions, PartitionPlan, free_ports, launch
from motlee_graph.runtime.local import run_team
from motlee_graph.runtime.node import NodeOptions, run_node
from motlee_graph.transport.messages import Hello
from motlee_graph.transport.wire import encode_message
from motlee_graph.transport.zenoh import ZenohSettings, ZenohTransport

TIMEOUT = 120.0


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    directory = tmp_path_factory.mktemp("resilience")
    yield directory
    assert processes_mentioning(str(directory)) == [], "a node process was left behind"


@pytest.fixture(scope="module")
def log3(workspace):
    return write_excerpt(MOBILE, workspace / "log3.mcap", 3.0)


@pytest.fixture(scope="module")
def log6(workspace):
    return write_excerpt(MOBILE, workspace / "log6.mcap", 6.0)


def by_robot(result) -> dict[str, dict]:
    return {(n["robot"] if n["generation"] == 0 else f"{n['robot']}.g{n['generation']}"): n for n in result.nodes}


def test_messages_later_than_the_deadline_are_counted_and_dropped(log3, workspace):
    """Every message is held 0-0.3 s, the deadline is 0.1 s: the late ones are dropped, never fused into
    a later frame, and every robot still reports every frame. (Holds start at 0 s, so that a third of the
    exchanges are in time even when a loaded machine delays the senders by tens of milliseconds.)"""
    out = workspace / "late.mcap"
    options = LaunchOptions(
        log3,
        out,
        method="none",
        config={"node": {"frame_deadline": 0.1}},
        faults=FaultConfig(delay=0.0, jitter=0.3, seed=1),
        timeout=TIMEOUT,
    )
    result = launch(options)
    assert result.merge.frames_with_tracks == {"r0": 30, "r1": 30, "r2": 30}
    for node in result.nodes:
        assert node["frames"] == 30
        assert sum(node["late"].values()) > 0 and sum(node["deadline_misses"].values()) > 0
        assert sum(node["exchanges_applied"].values()) > 0  # those in time are used
        assert node["robot_rejected"] == {}  # the robot was never handed an exchange of another frame
        assert node["transport_rejected"] == {}


def test_a_crashed_robot_rejoins_and_the_others_go_on(workspace):
    """r0 kills itself at 2.5 s of the log (SIGKILL) and restarts as generation 1: r1 and r2 run every frame,
    r0 rejoins at the team's frame with a Hello and track ids of its own generation."""
    # half speed: the restarted process (Python, gtsam, Zenoh) must start before the team's log runs out, on a
    # loaded machine too
    seconds = 10.0
    log = write_excerpt(MOBILE, workspace / "log10.mcap", seconds)
    out = workspace / "crash.mcap"
    options = LaunchOptions(
        log,
        out,
        method="none",
        config={"node": {"frame_deadline": 0.2}},
        crashes=(CrashPlan("r0", 2.5, 0.2),),
        pace=0.5,
        timeout=TIMEOUT,
    )
    result = launch(options)
    nodes = by_robot(result)
    assert set(nodes) == {"r0.g1", "r1", "r2"}  # generation 0 died without stats
    restarted = nodes["r0.g1"]
    first = read_log(log, groundtruth=False, topics=["/r0/odometry"]).frames[0].stamp
    rejoined = restarted["first_stamp"] - first
    assert 2.5 < rejoined < seconds - 1.0 and restarted["frames"] == round((seconds - rejoined) * 10)
    for other in ("r1", "r2"):
        node = nodes[other]
        assert node["frames"] == round(seconds * 10)
        assert node["messages_received"].get("hello") == 1
        gaps = node["link_gaps"]["r0"]
        # one gap, from the crash (or the frame before it, when that frame's exchange missed its deadline on a
        # loaded host) until r0 is back
        assert len(gaps) == 1 and gaps[0][0] == pytest.approx(2.5, abs=0.11) and gaps[0][1] <= rejoined + 0.5
    assert sum(restarted["exchanges_applied"].values()) > 0
    # the merged output: r0's frames up to the crash (from its journal) and after the rejoin
    merged = read_log(out, groundtruth=False)
    stamps = [round(f.stamp - first, 1) for f in merged.frames if "r0" in f.tracks]
    assert stamps[:25] == [round(0.1 * k, 1) for k in range(25)] and 2.5 not in stamps
    before = {t.id for f in merged.frames if f.stamp - first < 2.5 for r in f.tracks for t in f.tracks[r].tracks}
    team = {t.id for f in merged.frames for r in ("r1", "r2") if r in f.tracks for t in f.tracks[r].tracks}
    after = {
        t.id for f in merged.frames if f.stamp - first >= rejoined and "r0" in f.tracks for t in f.tracks["r0"].tracks
    }
    assert after, "the restarted robot reports tracks"
    # no id of the first run's numbering is made up again: r0's own new tracks are r0~1.*
    assert all(i.startswith("r0~1.") or i in team or i in before for i in after)
    assert all(not i.startswith("r0.") or i in team for i in after)


def test_a_partition_heals_and_the_robots_relink(log6, workspace):
    """r0 hears nobody (and nobody hears r0) for messages stamped 1.5-4 s: all go on, then re-link. Partition
    losses are decided by stamp, so the run is exactly its in-process twin's."""
    out = workspace / "partition.mcap"
    plans = (PartitionPlan("r0", "r1", 1.5, 4.0), PartitionPlan("r0", "r2", 1.5, 4.0))
    result = launch(LaunchOptions(log6, out, method="graph", config=NO_DEADLINE, partitions=plans, timeout=TIMEOUT))
    nodes = by_robot(result)
    assert nodes["r0"]["link_gaps"] == {"r1": [[1.5, 4.0]], "r2": [[1.5, 4.0]]}
    assert nodes["r1"]["link_gaps"] == {"r0": [[1.5, 4.0]], "r2": []}
    assert nodes["r2"]["link_gaps"] == {"r0": [[1.5, 4.0]], "r1": []}
    assert all(n["frames"] == 60 and n["deadline_misses"] == {} for n in nodes.values())
    twin = workspace / "partition_twin.mcap"
    run_team(
        log6,
        "graph",
        twin,
        NO_DEADLINE,
        partitions={
            "r0": (Partition("r1", 1.5, 4.0), Partition("r2", 1.5, 4.0)),
            "r1": (Partition("r0", 1.5, 4.0),),
            "r2": (Partition("r0", 1.5, 4.0),),
        },
    )
    assert_same_outputs(twin, out)
    merged = read_log(out, groundtruth=False)
    first = merged.frames[0].stamp
    both = [
        ({t.id for t in f.tracks["r0"].tracks}, {t.id for t in f.tracks["r1"].tracks})
        for f in merged.frames
        if f.stamp - first >= 4.5
    ]
    both = [(a, b) for a, b in both if a and b]
    assert both and sum(bool(a & b) for a, b in both) > 0.8 * len(both), (
        "after healing, r0 and r1 report the same objects under the same ids"
    )


def test_bad_peers_do_not_disturb_a_running_team(log3, workspace):
    """Three nodes (threads of this process, each with its own Zenoh session) while a rogue peer sprays
    garbage, wrong versions and unknown senders at them: all rejected and counted, and the team computes
    exactly what the replay computes."""
    scenario = read_log(log3, topics=[]).scenario
    ports = dict(zip(scenario.robots, free_ports(len(scenario.robots)), strict=True))
    results: dict = {}
    errors: list = []

    def node(robot: str) -> None:
        try:
            zenoh = ZenohSettings(
                listen=(f"tcp/127.0.0.1:{ports[robot]}",),
                connect=tuple(f"tcp/127.0.0.1:{ports[n]}" for n in scenario.neighbors(robot)),
                insecure=True,
            )
            options = NodeOptions(
                robot, log3, workspace / f"bad_{robot}.mcap", method="none", config=NO_DEADLINE, zenoh=zenoh, pace=4.0
            )
            results[robot] = run_node(options)
        except Exception as error:  # pragma: no cover - reported below
            errors.append(error)

    threads = [threading.Thread(target=node, args=(r,)) for r in scenario.robots]
    for thread in threads:
        thread.start()
    rogue = ZenohTransport(
        Scenario(name=scenario.name, robots=("mallory",), rate_hz=10.0, object_class="person"),
        "mallory",
        ZenohSettings(connect=tuple(f"tcp/127.0.0.1:{p}" for p in ports.values()), insecure=True),
    )
    valid = encode_message(Hello("mallory", 1.0))
    wrong_version = valid[:2] + b"\x09" + valid[3:]
    sent = 0
    try:
        deadline = time.monotonic() + 30
        while any(t.is_alive() for t in threads) and time.monotonic() < deadline:
            for robot in scenario.robots:
                rogue.publish_raw(f"motlee/{scenario.name}/{robot}/tracks/r1", b"\xde\xad\xbe\xef")
                rogue.publish_raw(f"motlee/{scenario.name}/{robot}/hello/r2", wrong_version)
                rogue.publish_raw(f"motlee/{scenario.name}/{robot}/hello/mallory", valid)
            sent += 1
            time.sleep(0.05)
    finally:
        rogue.close()
        for thread in threads:
            thread.join(30)
    assert not errors and set(results) == set(scenario.robots) and sent > 3
    for result in results.values():
        assert result.frames == 30
        rejected = result.transport_rejected
        assert rejected.get("malformed", 0) > 0 and rejected.get("wrong version", 0) > 0
        assert rejected.get("unknown sender", 0) > 0
    reference = workspace / "bad_replay.mcap"
    replay(log3, "none", reference, NO_DEADLINE, serialize=True)
    expected = read_log(reference, groundtruth=False)
    for robot in scenario.robots:
        mine = read_log(workspace / f"bad_{robot}.mcap", groundtruth=False)
        assert [[t.id for t in f.tracks[robot].tracks] for f in mine.frames] == [
            [t.id for t in f.tracks[robot].tracks] for f in expected.frames
        ]


def test_timeout_cleans_up_every_process(log6, workspace):
    out = workspace / "timeout.mcap"
    with pytest.raises(LaunchError, match="did not finish within 1 s") as caught:
        launch(LaunchOptions(log6, out, method="none", pace=1.0, timeout=1.0))
    assert len(caught.value.pids) == 3
    assert all(p not in processes_mentioning(str(out.parent)) for p in caught.value.pids)


def test_failing_node_is_reported_and_the_others_are_stopped(log6, workspace):
    out = workspace / "fail.mcap"
    # a node option that does not parse: every node exits with code 2 at once
    with pytest.raises(LaunchError, match=r"node r\d \(generation 0\) exited with code 2") as caught:
        launch(LaunchOptions(log6, out, method="none", timeout=TIMEOUT, node_args=("--pace", "fast")))
    assert "must be a finite number >= 0" in str(caught.value)
    assert all(p not in processes_mentioning(str(out.parent)) for p in caught.value.pids)


def test_ctrl_c_on_the_launcher_leaves_no_process_behind(workspace):
    # a log that runs (at --pace 1) far longer than the test waits, so the interrupt always lands mid-run
    log30 = write_excerpt(MOBILE, workspace / "log30.mcap", 30.0)
    out = workspace / "interrupted.mcap"
    workdir = workspace / "interrupted_nodes"
    command = [sys.executable, "-m", "motlee_graph", "launch", str(log30), "--output", str(out), "--method", "none"]
    launcher = subprocess.Popen(
        [*command, "--pace", "1", "--workdir", str(workdir), "--timeout", str(TIMEOUT)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job (`make test &`) inherits SIGINT ignored, and Python then keeps it ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60
        while len(processes_mentioning(str(workdir))) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(processes_mentioning(str(workdir))) >= 3, "the nodes did not start"
        time.sleep(1.0)
        launcher.send_signal(signal.SIGINT)
        _, stderr = launcher.communicate(timeout=30)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    assert launcher.returncode == 130, stderr
    assert "interrupted" in stderr
    assert processes_mentioning(str(workdir)) == []
    assert not Path(out).exists()
