"""A launched (authenticated) team and an unauthorised Zenoh peer on loopback: the peer connects to every node,
listens to the team's keys, and publishes well-formed messages on them in every robot's name (unsigned,
signed with its own key, and replays of the team's own envelopes it captured). Every one is rejected, none
is held against the robot it names, and the team's output equals the replay's bit for bit."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_runtime_launch import MOBILE, NO_DEADLINE, assert_same_outputs, processes_mentioning
from test_transport_wire import track_exchange

from motlee_graph.io import read_log
from motlee_graph.replay import replay
from motlee_graph.runtime.excerpt import write_excerpt
from motlee_graph.runtime.launcher import LaunchOptions, launch
from motlee_graph.transport.auth import Signer, generate_keys, load_team_keys
from motlee_graph.transport.messages import Hello
from motlee_graph.transport.wire import encode_message
from motlee_graph.transport.zenoh import ZenohSettings, zenoh_config

TIMEOUT = 120.0


def listen_endpoints(workdir: Path) -> list[str]:
    """The --listen endpoints of the launch's node processes (from their command lines, as ps shows them)."""
    endpoints = []
    for pid in processes_mentioning(str(workdir)):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        endpoints += [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--listen"]
    return endpoints


def test_an_unauthorised_peer_cannot_disturb_a_launched_team(tmp_path):
    zenoh = pytest.importorskip("zenoh")
    log = write_excerpt(MOBILE, tmp_path / "log3.mcap", 3.0)
    scenario = read_log(log, topics=[]).scenario
    team, robots = scenario.name, scenario.robots
    out, workdir = tmp_path / "team.mcap", tmp_path / "team.mcap.nodes"
    outcome: dict = {}

    def run() -> None:
        try:
            options = LaunchOptions(log, out, method="graph", config=NO_DEADLINE, pace=1.0, timeout=TIMEOUT)
            outcome["result"] = launch(options)
        except Exception as error:  # pragma: no cover - reported below
            outcome["error"] = error

    launcher = threading.Thread(target=run)
    launcher.start()
    deadline = time.monotonic() + 60
    while len(listen_endpoints(workdir)) < len(robots) and time.monotonic() < deadline:
        time.sleep(0.05)
    endpoints = listen_endpoints(workdir)
    assert len(endpoints) == len(robots), "the team did not start"
    for endpoint in endpoints:  # listening: so that the peer's session links to every node at once
        host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
        while time.monotonic() < deadline:
            try:
                socket.create_connection((host, int(port)), timeout=1).close()
                break
            except OSError:
                time.sleep(0.05)
    generate_keys(tmp_path / "mallory", robots)  # keys of her own, under the robots' names
    forgers = {r: Signer(load_team_keys(tmp_path / "mallory", r, ())) for r in robots}
    captured: list[tuple[str, bytes]] = []
    ours: set[bytes] = set()
    settings = ZenohSettings(connect=tuple(endpoints), insecure=True)
    session = zenoh.open(zenoh_config(settings))
    sent = 0
    try:

        def capture(sample) -> None:
            payload = bytes(sample.payload.to_bytes())
            if payload not in ours:  # a session also hears its own puts
                captured.append((str(sample.key_expr), payload))

        session.declare_subscriber(f"motlee/{team}/**", capture)
        rng = np.random.default_rng(0)
        while launcher.is_alive():
            for receiver in robots:
                for sender in (r for r in robots if r != receiver):
                    exchange = encode_message(track_exchange(rng, 4, sender=sender, receiver=receiver))
                    hello = encode_message(Hello(sender, 1e12))  # the far-future stamp that once stopped a wait
                    for kind, payload in (("tracks", exchange), ("hello", hello)):
                        key = f"motlee/{team}/{receiver}/{kind}/{sender}"
                        forged = forgers[sender].seal(key, payload)  # signed, but not with the robot's key
                        ours.update((payload, forged))
                        session.put(key, payload)  # unsigned
                        session.put(key, forged)
                        sent += 2
            for key, payload in captured[-6:]:  # the team's own envelopes, again
                session.put(key, payload)
                sent += 1
            time.sleep(0.05)
    finally:
        session.close()
        launcher.join(TIMEOUT)
    assert "error" not in outcome, outcome.get("error")
    result = outcome["result"]
    assert sent > 100 and captured
    reference = tmp_path / "replay.mcap"
    replay(log, "graph", reference, NO_DEADLINE, serialize=True)
    assert_same_outputs(reference, out)
    for node in result.nodes:
        rejected = node["transport_rejected"]
        assert rejected.get("unauthenticated", 0) > 0 and rejected.get("replayed", 0) > 0, node["robot"]
        assert set(rejected) <= {"unauthenticated", "replayed"}
        assert node["peer_rejected"] == {} and node["isolations"] == {} and node["robot_rejected"] == {}
        assert node["deadline_misses"] == {} and node["late"] == {}
    assert processes_mentioning(str(workdir)) == []
