"""The Zenoh transport on loopback (multicast scouting off, tcp/127.0.0.1 endpoints only)."""

from __future__ import annotations

import json
import logging
import struct
import time

import numpy as np
import pytest
from test_runtime_barrier import exchange, map_share
from test_transport_wire import assert_identical, track_exchange

from motlee_graph.io.messages import Scenario
from motlee_graph.runtime.faults import FaultConfig, FaultInjector
from motlee_graph.runtime.launcher import free_ports
from motlee_graph.transport.messages import Hello
from motlee_graph.transport.wire import encode_message
from motlee_graph.transport.zenoh import ZenohSettings, ZenohTransport, message_key, zenoh_config

T0 = 1_700_000_000.0
# r0 - r1 - r2 in a line: r2 is no neighbour of r0
SCENARIO = Scenario(
    name="zt", robots=("r0", "r1", "r2"), rate_hz=10.0, object_class="person", links=(("r0", "r1"), ("r1", "r2"))
)


def settings(listen: int, *connect: int) -> ZenohSettings:
    return ZenohSettings(
        listen=(f"tcp/127.0.0.1:{listen}",), connect=tuple(f"tcp/127.0.0.1:{p}" for p in connect), insecure=True
    )


def wait_for(condition, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


@pytest.fixture
def pair():
    """r1 and r0 connected over loopback TCP."""
    p0, p1 = free_ports(2)
    a = ZenohTransport(SCENARIO, "r0", settings(p0, p1))
    b = None
    try:
        b = ZenohTransport(SCENARIO, "r1", settings(p1, p0))
        assert a.wait_for_neighbors(10) == {"r1"}
        assert b.wait_for_neighbors(10, ["r0"]) == {"r0"}
        yield a, b
    finally:
        a.close()
        if b is not None:
            b.close()


def collect(transport, count: int, timeout: float = 10.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        transport.wait(0.1)
        got.extend(transport.drain())
    return got


def test_config_turns_scouting_off_and_sets_loopback_endpoints():
    config = zenoh_config(settings(7001, 7002))
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7001"]
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7002"]
    assert json.loads(zenoh_config(ZenohSettings(multicast_scouting=True)).get_json("scouting/multicast/enabled"))


def test_config_file_is_the_base(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{ // a comment: JSON5\n"
        '  metadata: { name: "robot-zero" },\n'
        '  listen: { endpoints: ["tcp/127.0.0.1:7999"] },\n'
        "}\n"
    )
    config = zenoh_config(ZenohSettings(config_file=str(path), connect=("tcp/127.0.0.1:7003",)))
    assert json.loads(config.get_json("metadata"))["name"] == "robot-zero"
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]  # not overridden
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7003"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    with pytest.raises(FileNotFoundError, match="Zenoh config file not found"):
        zenoh_config(ZenohSettings(config_file=str(tmp_path / "missing.json5")))
    (tmp_path / "bad.json5").write_text("{ not: valid: json5 }")
    with pytest.raises(ValueError, match="not a valid Zenoh config"):
        zenoh_config(ZenohSettings(config_file=str(tmp_path / "bad.json5")))


def test_names_must_fit_in_key_expressions():
    bad = Scenario(name="a/b", robots=("r0",), rate_hz=10.0, object_class="person")
    with pytest.raises(ValueError, match="team name 'a/b' cannot be used in a Zenoh key expression"):
        ZenohTransport(bad, "r0", ZenohSettings())
    assert message_key("t", "r1", "tracks", "r0") == "motlee/t/r1/tracks/r0"


def test_messages_arrive_exactly_and_in_order(pair):
    a, b = pair
    rng = np.random.default_rng(0)
    sent = [Hello("r0", T0), map_share("r0", T0)]
    sent += [track_exchange(rng, 5, sender="r0", receiver="r1") for _ in range(20)]
    for message in sent:
        a.publish(message)
    got = collect(b, len(sent))
    assert len(got) == len(sent)
    for mine, theirs in zip(sent, got, strict=True):
        assert_identical(mine, theirs)
    assert b.stats()["messages_received"] == {"hello": 1, "map": 1, "tracks": 20}
    assert a.stats()["bytes_sent"]["tracks"] == sum(len(encode_message(m)) for m in sent[2:])
    with pytest.raises(ValueError, match="cannot publish a message of 'r1'"):
        a.publish(Hello("r1", T0))
    with pytest.raises(ValueError, match="'r2' is not a neighbour"):
        a.publish(exchange("r0", T0, receiver="r2"))


def test_bad_peers_are_rejected_counted_and_logged(pair, caplog):
    a, b = pair
    caplog.set_level(logging.WARNING, logger="motlee_graph.transport.zenoh")
    hello = encode_message(Hello("r0", T0))
    wrong_version = hello[:2] + bytes([7]) + hello[3:]
    intruder = encode_message(Hello("mallory", T0))
    bad = [
        ("motlee/zt/r1/hello/r0", b"\x00garbage"),
        ("motlee/zt/r1/hello/r0", hello[:-1]),
        ("motlee/zt/r1/tracks/r0", b"MG\x01\x01" + struct.pack("<I", 3) + b"abc"),
        ("motlee/zt/r1/hello/r0", wrong_version),
        ("motlee/zt/r1/hello/mallory", intruder),
        ("motlee/zt/r1/hello/r2", hello),  # says r0, published as r2
        ("motlee/zt/r1/map/r0", hello),  # a Hello on a map key
        ("motlee/zt/r1/tracks/r0", encode_message(exchange("r0", T0, receiver="r2"))),
        ("motlee/zt/r1/bogus/r0", hello),
    ]
    for key, payload in bad:
        a.publish_raw(key, payload)
    a.publish(Hello("r0", T0 + 1))  # a good one after the bad ones
    got = collect(b, 1)
    assert got == [Hello("r0", T0 + 1)]
    assert wait_for(lambda: sum(b.rejected.values()) == len(bad))
    assert b.rejected == {
        "malformed": 3,
        "wrong version": 1,
        "unknown sender": 1,
        "sender mismatch": 1,
        "wrong kind": 1,
        "wrong receiver": 1,
        "bad key": 1,
    }
    text = caplog.text
    assert "r1 rejected a message on motlee/zt/r1/hello/r0: wrong version: wire format version 7" in text
    assert "unknown sender: 'mallory' is not a robot of the scenario" in text
    assert "malformed: bad magic" in text and "malformed: header says 11 body bytes, payload has 10" in text


def test_messages_from_a_non_neighbor_are_rejected(pair):
    a, b = pair
    b.publish_raw("motlee/zt/r0/hello/r2", encode_message(Hello("r2", T0)))
    assert wait_for(lambda: a.rejected.get("not a neighbour") == 1)
    assert a.drain() == []


def test_injected_loss_and_delay_keep_each_senders_order():
    p0, p1 = free_ports(2)
    faults = FaultInjector(FaultConfig(drop_probability=0.3, jitter=0.05, seed=3), "r1", T0)
    a = ZenohTransport(SCENARIO, "r0", settings(p0, p1))
    try:
        b = ZenohTransport(SCENARIO, "r1", settings(p1, p0), faults=faults)
        try:
            assert a.wait_for_neighbors(10) == {"r1"}
            stamps = [T0 + 0.1 * k for k in range(60)]
            for stamp in stamps:
                a.publish(exchange("r0", stamp, receiver="r1"))
            got, losses = [], []
            deadline = time.monotonic() + 10
            while len(got) + len(losses) < len(stamps) and time.monotonic() < deadline:
                b.wait(0.1)
                got.extend(b.drain())
                losses.extend(b.drain_losses())
            expected_lost = [s for s in stamps if faults.verdict("r0", "tracks", s).lost]
            assert [s for _, _, s in losses] == expected_lost and expected_lost
            assert [m.stamp for m in got] == [s for s in stamps if s not in expected_lost]
            assert b.stats()["lost"] == {"drop": len(expected_lost)}
        finally:
            b.close()
    finally:
        a.close()


def test_liveliness_tracks_neighbors_coming_and_going(pair):
    a, b = pair
    assert b.alive_neighbors() == {"r0"} and b.done_neighbors() == set()
    a.mark_done()
    assert wait_for(lambda: b.done_neighbors() == {"r0"})
    assert b.wait_until_done(5, ["r0"])
    a.close()
    assert wait_for(lambda: b.alive_neighbors() == set())
