"""A node fed decodable but hostile messages by a neighbour: nothing raises, every bad message is rejected,
counted and struck against its sender, and the node computes exactly what it computes without them.

Robot r0 runs as a node (:func:`~motlee_graph.runtime.node.run_node`) over a scripted network: per frame it
delivers what r0 received in the in-process replay (recorded once), after r0 has published its own messages,
one message per wait as a network would; hostile messages of a frame arrive first. Since the neighbours'
honest messages are what they sent in the replay, r0's output must equal its replay output exactly whenever
the hostile ones are rejected.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_runtime_barrier import T0, exchange, map_share

from motlee_graph.config import load_config
from motlee_graph.io import read_log
from motlee_graph.io.messages import Pose
from motlee_graph.replay import make_aligners
from motlee_graph.robot import Robot
from motlee_graph.runtime.barrier import BarrierTransport, FrameInbox
from motlee_graph.runtime.excerpt import write_excerpt
from motlee_graph.runtime.node import NodeOptions, run_node
from motlee_graph.runtime.peers import PeerGuard
from motlee_graph.team import Team
from motlee_graph.transport.inprocess import InProcessBus
from motlee_graph.transport.messages import Hello, MapShare, TrackExchange

MOBILE = Path(__file__).resolve().parents[1] / "data" / "mobile.mcap"
METHOD = "none"
PATIENT = {"node": {"frame_deadline": 5.0, "bad_message_limit": 1_000_000}}


class RecordingBus(InProcessBus):
    """The replay's bus, keeping what r0 is delivered in each frame (through the wire format)."""

    def __init__(self, scenario):
        super().__init__(scenario, serialize=True)
        self.delivered: dict[float, list] = {}
        self.stamp = None

    def open_frame(self, stamp: float) -> None:
        self.stamp = stamp

    def drain(self, robot: str) -> list:
        messages = super().drain(robot)
        if robot == "r0":
            self.delivered[self.stamp] = list(messages)
        return messages


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 2 s excerpt, what r0 gets in each frame of its replay, and r0's replay tracks per frame."""
    log = write_excerpt(MOBILE, tmp_path_factory.mktemp("peers") / "log2.mcap", 2.0)
    data = read_log(log, groundtruth=False)
    cfg = load_config(PATIENT)
    scenario = data.scenario
    robots = {n: Robot(n, scenario, cfg, make_aligners(METHOD, n, scenario, cfg)) for n in scenario.robots}
    bus = RecordingBus(scenario)
    team = Team(robots, bus)
    tracks = [team.step(frame)["r0"].tracks for frame in data.frames]
    return log, bus.delivered, tracks


class ScriptedNetwork:
    """r0's network: after r0 publishes its exchange of frame s, ``hostile[s]`` is there at once and the
    neighbours' honest messages of s come one per :meth:`wait`, r1's last (so that a wrongly settled r1 is
    not waited for, and its exchange then arrives late)."""

    def __init__(self, honest: dict[float, list], hostile: dict[float, list] | None = None):
        self.honest = honest
        self.hostile = hostile or {}
        self.ready: list = []
        self.coming: list = []
        self.published = 0

    def publish(self, message) -> None:
        self.published += 1
        if isinstance(message, TrackExchange) and message.receiver == "r1":  # r0's last message of a frame
            self.ready.extend(self.hostile.get(message.stamp, ()))
            self.coming.extend(sorted(self.honest.get(message.stamp, ()), key=lambda m: m.sender == "r1"))

    def drain(self) -> list:
        out, self.ready = self.ready, []
        return out

    def drain_losses(self) -> list:
        return []

    def wait(self, timeout: float) -> bool:
        if self.coming:
            self.ready.append(self.coming.pop(0))
            return True
        return False

    def alive_neighbors(self) -> set[str]:
        return {"r1", "r2"}

    def wait_for_neighbors(self, timeout, neighbors=None) -> set[str]:
        return {"r1", "r2"}

    def mark_done(self) -> None:
        pass

    def wait_until_done(self, timeout, neighbors=None) -> bool:
        return True

    def stats(self) -> dict:
        return {}


def run_r0(log, network, out: Path, config=PATIENT):
    options = NodeOptions("r0", log, out, method=METHOD, config=config)
    return run_node(options, transport=network)


def assert_same_tracks(expected: list, out: Path) -> None:
    frames = read_log(out, groundtruth=False).frames
    assert len(frames) == len(expected)
    for frame, reference in zip(frames, expected, strict=True):
        mine = frame.tracks["r0"].tracks
        assert [t.id for t in mine] == [t.id for t in reference.tracks], frame.stamp
        for a, b in zip(mine, reference.tracks, strict=True):
            np.testing.assert_array_equal(a.position, b.position)
            np.testing.assert_array_equal(a.covariance, b.covariance)


def test_the_scripted_node_computes_what_the_replay_computes(recorded, tmp_path):
    log, honest, tracks = recorded
    result = run_r0(log, ScriptedNetwork(honest), tmp_path / "r0.mcap")
    assert_same_tracks(tracks, tmp_path / "r0.mcap")
    assert result.late == {} and result.deadline_misses == {} and result.peer_rejected == {}
    assert result.exchanges_applied == {"r1": 20, "r2": 20}


def test_a_hello_from_the_far_future_does_not_stop_the_wait_for_its_sender(recorded, tmp_path):
    """Before: the Hello settled r1 for every later frame, so r0 stopped waiting for it and dropped its
    exchanges as late (from the second frame on: 19 of 20 here)."""
    log, honest, tracks = recorded
    first = min(honest)
    result = run_r0(log, ScriptedNetwork(honest, {first: [Hello("r1", first + 1e9)]}), tmp_path / "r0.mcap")
    assert result.late == {} and result.exchanges_applied == {"r1": 20, "r2": 20}
    assert result.peer_rejected == {"stamp out of window": 1}
    assert_same_tracks(tracks, tmp_path / "r0.mcap")


# ---------------------------------------------------------------------------------------------- fuzzing


def _negdef(k: int) -> np.ndarray:
    return -np.eye(k)


def _first_row(array: np.ndarray, value) -> np.ndarray:
    out = np.array(array, dtype=float)
    out[0] = value
    return out


def _measured_row0(message: TrackExchange, **changes) -> TrackExchange:
    """Row 0 measured with sane values, then ``changes`` (so that only the change makes it bad)."""
    observed = np.array(message.observed, dtype=bool)
    observed[0] = True
    fields = {
        "observed": observed,
        "info_vectors": _first_row(message.info_vectors, np.zeros(2)),
        "info_matrices": _first_row(message.info_matrices, np.eye(2)),
        "measurements": _first_row(message.measurements, np.zeros(2)),
        "measurement_covariances": _first_row(message.measurement_covariances, np.eye(2)),
    }
    fields.update(changes)
    return dataclasses.replace(message, **fields)


BAD_NUMBERS = [np.nan, np.inf, -np.inf, 1e300, -1e300, 1e7]
EXCHANGE_MUTATIONS = {
    "state": lambda m, x: dataclasses.replace(m, states=_first_row(m.states, np.full(4, x))),
    "covariance negative definite": lambda m, x: dataclasses.replace(
        m, covariances=_first_row(m.covariances, _negdef(4))
    ),
    "covariance singular": lambda m, x: dataclasses.replace(m, covariances=_first_row(m.covariances, np.zeros((4, 4)))),
    "covariance asymmetric": lambda m, x: dataclasses.replace(
        m, covariances=_first_row(m.covariances, m.covariances[0] + np.triu(np.ones((4, 4)), 1))
    ),
    "covariance value": lambda m, x: dataclasses.replace(
        m, covariances=_first_row(m.covariances, np.where(np.eye(4, dtype=bool), x, 0.0))
    ),
    "information negative definite": lambda m, x: _measured_row0(
        m, info_matrices=_first_row(m.info_matrices, _negdef(2))
    ),
    "information vector": lambda m, x: _measured_row0(m, info_vectors=_first_row(m.info_vectors, np.full(2, x * 1e12))),
    "measurement": lambda m, x: _measured_row0(m, measurements=_first_row(m.measurements, np.full(2, x))),
    "measurement covariance negative": lambda m, x: _measured_row0(
        m, measurement_covariances=_first_row(m.measurement_covariances, _negdef(2))
    ),
    "hits negative": lambda m, x: dataclasses.replace(m, hits=_first_row(m.hits, -1).astype(np.int64)),
    "staleness huge": lambda m, x: dataclasses.replace(m, staleness=_first_row(m.staleness, 2**62).astype(np.int64)),
    "odometry": lambda m, x: dataclasses.replace(m, odometry=Pose(x, 0.0, 0.0)),
    "stamp far ahead": lambda m, x: dataclasses.replace(m, stamp=m.stamp + 1e6),
}
MAP_MUTATIONS = {
    "landmark position": lambda m, x: dataclasses.replace(
        m, landmarks=(dataclasses.replace(m.landmarks[0], position=np.full(2, x)), *m.landmarks[1:])
    ),
    "landmark covariance negative": lambda m, x: dataclasses.replace(
        m, landmarks=(dataclasses.replace(m.landmarks[0], covariance=_negdef(2)), *m.landmarks[1:])
    ),
    "landmark seen after the map": lambda m, x: dataclasses.replace(
        m, landmarks=(dataclasses.replace(m.landmarks[0], last_seen=m.stamp + 5.0), *m.landmarks[1:])
    ),
    "landmark recency": lambda m, x: dataclasses.replace(
        m, landmarks=(dataclasses.replace(m.landmarks[0], recency=-3), *m.landmarks[1:])
    ),
    "odometry covariance negative": lambda m, x: dataclasses.replace(m, odometry_covariance=_negdef(3)),
    "stamp far behind": lambda m, x: dataclasses.replace(m, stamp=m.stamp - 1e6),
}


@st.composite
def hostile_plan(draw, honest: dict[float, list]):
    """1-4 hostile messages, each a mutation of an honest message of some frame, delivered in that frame."""
    stamps = sorted(honest)
    plan: dict[float, list] = defaultdict(list)
    for _ in range(draw(st.integers(1, 4))):
        stamp = stamps[draw(st.integers(0, len(stamps) - 1))]
        candidates = [
            m
            for m in honest[stamp]
            if (isinstance(m, TrackExchange) and len(m)) or (isinstance(m, MapShare) and m.landmarks)
        ]
        value = draw(st.sampled_from(BAD_NUMBERS))
        if not candidates or draw(st.booleans()):
            plan[stamp].append(
                Hello(draw(st.sampled_from(["r1", "r2"])), stamp + draw(st.sampled_from([-1e9, 50.0, 1e9])))
            )
            continue
        base = draw(st.sampled_from(candidates))
        mutations = EXCHANGE_MUTATIONS if isinstance(base, TrackExchange) else MAP_MUTATIONS
        name = draw(st.sampled_from(sorted(mutations)))
        plan[stamp].append(mutations[name](base, value))
    return dict(plan)


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def test_hostile_messages_are_rejected_and_change_nothing(recorded, fuzz_dir):
    log, honest, tracks = recorded

    @settings(max_examples=12, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(hostile_plan(honest))
    def check(plan):
        out = fuzz_dir / "r0.mcap"
        for stale in fuzz_dir.iterdir():
            stale.unlink()
        result = run_r0(log, ScriptedNetwork(honest, plan), out)
        sent = sum(len(v) for v in plan.values())
        assert sum(result.peer_rejected.values()) == sent, (plan, result.peer_rejected)
        assert result.robot_rejected == {} and result.late == {} and result.deadline_misses == {}
        assert_same_tracks(tracks, out)

    check()


# ---------------------------------------------------------------------------------------------- isolation


def test_a_neighbour_that_keeps_sending_bad_data_is_isolated_for_a_while(recorded, tmp_path):
    """Three bad messages from r1 in frame 2: r1 is isolated for 0.5 s of log time (5 frames): its messages
    are dropped and it is not waited for (no deadline misses); then it is heard again."""
    log, honest, _ = recorded
    stamps = sorted(honest)
    bad = Hello("r1", stamps[2] + 1e9)
    config = {"node": {"frame_deadline": 5.0, "bad_message_limit": 3, "isolation_period": 0.5}}
    result = run_r0(log, ScriptedNetwork(honest, {stamps[2]: [bad, bad, bad]}), tmp_path / "r0.mcap", config)
    assert result.isolations == {"r1": 1}
    assert result.peer_rejected["stamp out of window"] == 3
    assert result.peer_rejected["isolated"] > 0
    assert result.deadline_misses == {}
    # frames 0-1 fused r1; frame 2 (r1's exchange came after the strikes) to 6 did not; 7 on did again
    assert result.exchanges_applied == {"r1": 20 - 5, "r2": 20}
    assert result.link_gaps["r1"] == [[pytest.approx(0.2, abs=1e-3), pytest.approx(0.7, abs=1e-3)]]


def test_guard_windows_and_strikes():
    guard = PeerGuard("r0", ("r1", "r2"), (T0, T0 + 10.0), window=2.0, limit=2, isolation=1.0)
    assert guard.admit(Hello("r1", T0 + 1.0), T0)
    assert guard.admit(Hello("r1", T0 + 11.5), None)  # within the window of the log's last frame
    assert not guard.admit(Hello("r1", T0 + 12.5), None)  # outside the log's span by more than the window
    assert not guard.admit(Hello("r1", T0 + 2.5), T0)  # too far ahead of the current frame
    assert guard.isolations == {"r1": 1} and guard.isolated(T0 + 0.5) == {"r1"}
    assert not guard.admit(Hello("r1", T0 + 0.5), T0 + 0.5)
    assert guard.admit(Hello("r2", T0 + 0.5), T0 + 0.5)
    assert guard.isolated(T0 + 1.0) == set() and guard.admit(Hello("r1", T0 + 1.0), T0 + 1.0)
    assert guard.rejected == {"stamp out of window": 2, "isolated": 1}
    assert not guard.admit(map_share("r2", float("nan")), T0)
    assert guard.rejected["bad values"] == 1 and guard.strikes["r2"] == 1


def test_the_inbox_holds_a_bounded_number_of_messages_per_sender():
    inbox = FrameInbox("r0", ("r1", "r2"), max_pending=3)
    inbox.open_frame(T0)
    assert all(inbox.add(exchange("r1", T0 + 0.1 * k)) for k in (1, 2, 3))
    assert not inbox.add(exchange("r1", T0 + 0.4)) and not inbox.add(map_share("r1", T0 + 0.4))
    assert inbox.add(exchange("r1", T0))  # the current frame's exchange is never held back
    assert inbox.add(exchange("r2", T0 + 0.1))
    assert inbox.refused == {"r1": 2}
    inbox.open_frame(T0 + 0.1)  # one early exchange of r1 moves in: room for one more
    assert inbox.add(map_share("r1", T0 + 0.1)) and not inbox.add(map_share("r1", T0 + 0.1))
    inbox.take()
    assert inbox.add(exchange("r1", T0 + 0.4))


def test_barrier_does_not_wait_for_an_isolated_neighbour():
    network = ScriptedNetwork({})
    guard = PeerGuard("r0", ("r1", "r2"), (T0, T0 + 10.0), window=2.0, limit=1, isolation=5.0)
    barrier = BarrierTransport(network, "r0", ("r1", "r2"), deadline=0.05, guard=guard)
    barrier.open_frame(T0)
    network.ready = [Hello("r1", T0 + 100.0), exchange("r2", T0)]
    delivered = barrier.drain("r0")
    assert [m.sender for m in delivered] == ["r2"] and barrier.misses == {}
