"""Robot-to-robot messages over Zenoh (peer mode), in the wire format of :mod:`motlee_graph.transport.wire`.

Key expressions, for team T (by default the scenario's name)::

    motlee/T/<receiver>/tracks/<sender>   TrackExchange from sender to receiver
    motlee/T/<receiver>/map/<sender>      MapShare of sender, to each of its neighbours
    motlee/T/<receiver>/hello/<sender>    Hello of a (re)started sender, to each of its neighbours
    motlee/T/<robot>/alive                liveliness token of a running robot node
    motlee/T/<robot>/done                 liveliness token of a node that has finished its last frame

Each robot declares one subscriber, ``motlee/T/<robot>/**``. Map shares and hellos are sent to each neighbour
rather than to a wildcard: in peer mode Zenoh sends one copy per subscribing peer anyway, so this costs no
bandwidth, it keeps to the scenario's communication graph, and each (sender, receiver) pair is one ordered
stream (one subscriber, one link): the frame barrier relies on that (:mod:`motlee_graph.runtime.barrier`).
Publishers are reliable and block rather than drop when a queue is full.

Authentication (:mod:`motlee_graph.transport.auth`): with ``ZenohSettings.keys`` every message goes out in
an envelope signed with this robot's Ed25519 key, and an incoming one is opened with its sender's public key
before anything else is read: an unsigned, forged, misdirected or replayed message is rejected as
``unauthenticated`` or ``replayed`` and never attributed to the robot it claims to be from. Without keys a
transport refuses to open unless ``ZenohSettings.insecure`` says so.

Incoming samples are checked before the node sees them: the key must be ``motlee/T/<me>/<kind>/<sender>``,
the envelope must be signed by that sender (unless insecure), the payload must decode
(:class:`~motlee_graph.transport.wire.WireFormatError` otherwise; a wrong format version is counted
apart), the sender must be a robot of the scenario and a neighbour, must match the key, and the type
must match the kind. Rejections are counted in :attr:`ZenohTransport.rejected` by reason and logged; they
never raise into the node. Fault injection (:mod:`motlee_graph.runtime.faults`) is applied here, on arrival.

Zenoh itself is configured by :func:`zenoh_config`: multicast scouting is off unless asked for (tests and
launches on one machine use loopback TCP endpoints only), gossip stays on so that peers learn of each other
through the endpoints given; a Zenoh JSON5 config file (e.g. for TLS or access control) can be the base.
"""

from __future__ import annotations

import heapq
import json
import logging
import re
import threading
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..extras import require
from ..io.messages import Scenario
from .auth import AuthError, Signer, Verifier, load_team_keys
from .base import Transport
from .messages import Hello, MapShare, TrackExchange
from .wire import SUPPORTED_VERSIONS, WireFormatError, decode_message, encode_message, peek_header

ZENOH_FEATURE = "the Zenoh transport (motlee-graph node, launch)"

__all__ = ["KEY_ROOT", "ZenohSettings", "ZenohTransport", "access_control_policy", "message_key", "zenoh_config"]

logger = logging.getLogger(__name__)

KEY_ROOT = "motlee"
_KINDS = {"tracks": TrackExchange, "map": MapShare, "hello": Hello}
_CHUNK = re.compile(r"^[A-Za-z0-9_.~+-]+$")
_LOG_FIRST = 10  # log every rejection of a reason up to this count, then every _LOG_EVERY-th
_LOG_EVERY = 1000


def _check_chunk(text: str, what: str) -> str:
    if not _CHUNK.match(text or ""):
        raise ValueError(
            f"{what} {text!r} cannot be used in a Zenoh key expression: use letters, digits and _ . ~ + - only"
        )
    return text


def message_key(team: str, receiver: str, kind: str, sender: str) -> str:
    """The key expression of a ``kind`` message (tracks, map, hello) from ``sender`` to ``receiver``."""
    return f"{KEY_ROOT}/{team}/{receiver}/{kind}/{sender}"


@dataclass(frozen=True)
class ZenohSettings:
    """How a node joins the Zenoh network.

    ``listen``/``connect``: Zenoh endpoints such as ``tcp/127.0.0.1:7447`` or ``tls/robot1.local:7447``.
    ``multicast_scouting``: let peers find each other by UDP multicast (off by default: give endpoints).
    ``config_file``: a Zenoh JSON5 config used as the base (TLS, access control, ...); the options above
    are written over it only when given (endpoints non-empty; scouting is always set).
    ``team``: the key-expression namespace; None means the scenario's name.
    ``keys``: the directory of this robot's private key and the team's public keys
    (:mod:`motlee_graph.transport.auth`); every message is then signed and checked.
    ``insecure``: run without keys (anyone who reaches the network can speak for any robot); a transport
    without ``keys`` refuses to open unless this is set.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    config_file: str | None = None
    team: str | None = None
    keys: str | None = None
    insecure: bool = False

    def __post_init__(self):
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))


def zenoh_config(settings: ZenohSettings):
    """The :class:`zenoh.Config` of a peer for ``settings``."""
    zenoh = require("zenoh", "zenoh", ZENOH_FEATURE)

    if settings.config_file is not None:
        path = Path(settings.config_file)
        if not path.exists():
            raise FileNotFoundError(f"Zenoh config file not found: {path}")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as error:  # zenoh raises its own ZError
            raise ValueError(f"{path}: not a valid Zenoh config ({error})") from None
    else:
        config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    if settings.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    if settings.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    return config


def access_control_policy(team: str, robots: Sequence[str]) -> dict:
    """A Zenoh ``access_control`` block for a team whose robots authenticate with mTLS certificates whose
    common name is the robot's name: every robot may declare its subscriber and liveliness tokens and send
    to the team, but a peer is only *heard* when it publishes as itself (``motlee/<team>/*/*/<its name>``).
    Together with the transport's own check that a payload's sender matches its key, no peer can speak for
    another robot. Everything else is denied. Put it under ``access_control`` in a Zenoh JSON5 config."""
    for name in (team, *robots):
        _check_chunk(name, "name")
    root = f"{KEY_ROOT}/{team}"
    rules = [
        {
            "id": "team plumbing",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": ["declare_subscriber", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [f"{root}/**"],
        },
        {
            "id": "send to the team",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put"],
            "key_exprs": [f"{root}/**"],
        },
    ]
    rules += [
        {
            "id": f"{robot} speaks for itself",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["put"],
            "key_exprs": [f"{root}/*/*/{robot}"],
        }
        for robot in robots
    ]
    subjects = [{"id": f"robot {robot}", "cert_common_names": [robot]} for robot in robots]
    policies = [{"rules": ["team plumbing", "send to the team"], "subjects": [s["id"] for s in subjects]}]
    policies += [{"rules": [f"{robot} speaks for itself"], "subjects": [f"robot {robot}"]} for robot in robots]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


class ZenohTransport(Transport):
    """Robot ``robot``'s link to its neighbours over a Zenoh peer session.

    ``faults`` is an optional :class:`~motlee_graph.runtime.faults.FaultInjector` for this receiver.
    Thread safety: Zenoh calls :meth:`_on_sample` on its own threads; everything it touches is guarded by
    one condition variable, on which :meth:`wait` sleeps.
    """

    def __init__(self, scenario: Scenario, robot: str, settings: ZenohSettings | None = None, *, faults=None):
        # one piece on purpose: the checks, the keys, the session and its subscribers are opened in this order,
        # and a failure part-way must close what was opened (the try at the end)
        zenoh = require("zenoh", "zenoh", ZENOH_FEATURE)

        settings = settings or ZenohSettings()
        if robot not in scenario.robots:
            raise ValueError(f"robot {robot!r} is not in the scenario's robots {list(scenario.robots)}")
        self.scenario = scenario
        self.robot = _check_chunk(robot, "robot name")
        self.team = _check_chunk(settings.team or scenario.name, "team name")
        for name in scenario.robots:
            _check_chunk(name, "robot name")
        self.neighbors = tuple(scenario.neighbors(robot))
        if settings.keys is not None:
            keys = load_team_keys(settings.keys, robot, self.neighbors)
            self._signer, self._verifier = Signer(keys), Verifier(keys)
        elif settings.insecure:
            self._signer = self._verifier = None
            logger.warning("%s: running WITHOUT authentication (insecure): any peer can speak for any robot", robot)
        else:
            raise ValueError(
                f"{robot}: refusing to join the team unauthenticated: give the team's keys (--keys DIR, "
                "ZenohSettings.keys) or ask for an insecure run explicitly (--insecure)"
            )
        self.settings = settings
        self.faults = faults
        self._cond = threading.Condition()
        self._inbox: list = []
        self._losses: list[tuple[str, str, float]] = []
        self._delayed: list[tuple[float, int, object]] = []  # (release time, sequence, message) heap
        self._release_after: dict[str, float] = {}  # per sender: delays keep each sender's order
        self._sequence = 0
        self._alive: set[str] = set()
        self._done: set[str] = set()
        self._closed = False
        self.rejected: Counter[str] = Counter()
        self.lost: Counter[str] = Counter()
        self.bytes_sent: Counter[str] = Counter()
        self.envelope_bytes_sent = 0
        self.messages_sent: Counter[str] = Counter()
        self.bytes_received = 0
        self.messages_received: Counter[str] = Counter()
        self._session = zenoh.open(zenoh_config(settings))
        try:
            self._publishers: dict[tuple[str, str], object] = {}
            for neighbor in self.neighbors:
                for kind in _KINDS:
                    self._publishers[(neighbor, kind)] = self._session.declare_publisher(
                        message_key(self.team, neighbor, kind, robot),
                        congestion_control=zenoh.CongestionControl.BLOCK,
                        reliability=zenoh.Reliability.RELIABLE,
                    )
            # the subscriber before the token: a peer that sees the token also knows the subscriber
            self._subscriber = self._session.declare_subscriber(f"{KEY_ROOT}/{self.team}/{robot}/**", self._on_sample)
            self._liveliness = self._session.liveliness().declare_subscriber(
                f"{KEY_ROOT}/{self.team}/*/*", self._on_liveliness, history=True
            )
            self._token = self._session.liveliness().declare_token(f"{KEY_ROOT}/{self.team}/{robot}/alive")
            self._done_token = None
        except BaseException:
            self._session.close()
            raise

    # ------------------------------------------------------------------------------------------ sending

    def publish(self, message) -> None:
        """Send ``message``: an exchange to its receiver, a map share or hello to every neighbour."""
        if message.sender != self.robot:
            raise ValueError(f"{self.robot}: cannot publish a message of {message.sender!r}")
        kind = next(k for k, cls in _KINDS.items() if isinstance(message, cls))
        targets = [message.receiver] if kind == "tracks" else list(self.neighbors)
        payload = encode_message(message)
        for target in targets:
            publisher = self._publishers.get((target, kind))
            if publisher is None:
                raise ValueError(f"{self.robot}: {target!r} is not a neighbour")
            sealed = self._seal(message_key(self.team, target, kind, self.robot), payload)
            publisher.put(sealed)
            with self._cond:
                self.envelope_bytes_sent += len(sealed) - len(payload)
        self.bytes_sent[kind] += len(payload) * len(targets)
        self.messages_sent[kind] += len(targets)

    def _seal(self, key: str, payload: bytes) -> bytes:
        return payload if self._signer is None else self._signer.seal(key, payload)

    def publish_raw(self, key: str, payload: bytes, *, sign: bool = False) -> None:
        """Put raw bytes on any key (for tests of misbehaving peers); ``sign``: in this robot's envelope."""
        self._session.put(key, self._seal(key, payload) if sign else payload)

    # ------------------------------------------------------------------------------------------ receiving

    def _reject(self, reason: str, key: str, detail: str) -> None:
        with self._cond:
            self.rejected[reason] += 1
            count = self.rejected[reason]
        if count <= _LOG_FIRST or count % _LOG_EVERY == 0:
            logger.warning("%s rejected a message on %s: %s: %s (%d so far)", self.robot, key, reason, detail, count)

    def _on_sample(self, sample) -> None:
        key = "?"
        try:
            key = str(sample.key_expr)
            payload = bytes(sample.payload.to_bytes())
            self._accept(key, payload)
        except Exception as error:  # never let a bad sample take the Zenoh thread (or the node) down
            self._reject("internal error", key, repr(error))

    def _accept(self, key: str, payload: bytes) -> None:
        # One function on purpose: a sequence of guards (key, kind, envelope, decoding, sender, neighbourhood,
        # message kind, receiver), each rejecting with its own reason, in the order a message is checked.
        parts = key.split("/")
        if len(parts) != 5 or parts[0] != KEY_ROOT or parts[1] != self.team or parts[2] != self.robot:
            self._reject("bad key", key, "expected motlee/<team>/<receiver>/<kind>/<sender>")
            return
        kind, key_sender = parts[3], parts[4]
        if kind not in _KINDS:
            self._reject("bad key", key, f"unknown kind {kind!r} (known: {', '.join(_KINDS)})")
            return
        with self._cond:
            self.bytes_received += len(payload)
        if self._verifier is not None:
            try:
                payload = self._verifier.open(key, key_sender, payload)
            except AuthError as error:
                self._reject(error.reason, key, str(error))
                return
        try:
            version, _, _ = peek_header(payload)
        except WireFormatError as error:
            self._reject("malformed", key, str(error))
            return
        if version not in SUPPORTED_VERSIONS:
            self._reject(
                "wrong version", key, f"wire format version {version}, this node reads {sorted(SUPPORTED_VERSIONS)}"
            )
            return
        try:
            message = decode_message(payload)
        except WireFormatError as error:
            self._reject("malformed", key, str(error))
            return
        sender = message.sender
        if sender not in self.scenario.robots:
            self._reject(
                "unknown sender", key, f"{sender!r} is not a robot of the scenario {list(self.scenario.robots)}"
            )
            return
        if sender != key_sender:
            self._reject("sender mismatch", key, f"message from {sender!r} published as {key_sender!r}")
            return
        if sender not in self.neighbors:
            self._reject("not a neighbour", key, f"{sender!r} is not a neighbour of {self.robot}")
            return
        if not isinstance(message, _KINDS[kind]):
            self._reject("wrong kind", key, f"a {type(message).__name__} on a {kind!r} key")
            return
        if isinstance(message, TrackExchange) and message.receiver != self.robot:
            self._reject("wrong receiver", key, f"exchange addressed to {message.receiver!r}")
            return
        verdict = self.faults.verdict(sender, kind, message.stamp) if self.faults is not None else None
        with self._cond:
            self.messages_received[kind] += 1
            if verdict is not None and verdict.lost:
                self.lost[verdict.reason] += 1
                self._losses.append((sender, kind, message.stamp))
            elif verdict is not None and verdict.delay > 0:
                release = max(time.monotonic() + verdict.delay, self._release_after.get(sender, 0.0))
                self._release_after[sender] = release
                self._sequence += 1
                heapq.heappush(self._delayed, (release, self._sequence, message))
            elif self._release_after.get(sender, 0.0) > time.monotonic():
                # a sender's messages stay in order behind its delayed ones
                self._sequence += 1
                heapq.heappush(self._delayed, (self._release_after[sender], self._sequence, message))
            else:
                self._inbox.append(message)
            self._cond.notify_all()

    def _on_liveliness(self, sample) -> None:
        import zenoh

        try:
            parts = str(sample.key_expr).split("/")
            if len(parts) != 4 or parts[3] not in ("alive", "done"):
                return
            robot, what = parts[2], parts[3]
            target = self._alive if what == "alive" else self._done
            with self._cond:
                if sample.kind == zenoh.SampleKind.PUT:
                    target.add(robot)
                else:
                    target.discard(robot)
                self._cond.notify_all()
            if robot in self.neighbors and what == "alive":
                up = sample.kind == zenoh.SampleKind.PUT
                logger.info("%s: neighbour %s is %s", self.robot, robot, "up" if up else "down")
        except Exception as error:
            logger.error("%s: bad liveliness sample: %r", self.robot, error)

    def _release(self) -> None:
        """Move delayed messages whose time has come into the inbox (call with the lock held)."""
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            self._inbox.append(heapq.heappop(self._delayed)[2])

    def drain(self, robot: str | None = None) -> list:
        """The messages delivered to this robot since the last call, in arrival order."""
        if robot is not None and robot != self.robot:
            raise ValueError(f"this transport belongs to {self.robot!r}, not {robot!r}")
        with self._cond:
            self._release()
            messages, self._inbox = self._inbox, []
        return messages

    def drain_losses(self) -> list[tuple[str, str, float]]:
        """``(sender, kind, stamp)`` of the messages lost by fault injection since the last call."""
        with self._cond:
            losses, self._losses = self._losses, []
        return losses

    def wait(self, timeout: float) -> bool:
        """Sleep until something arrives (or is lost), a neighbour comes or goes, or ``timeout`` [s] passes."""
        deadline = time.monotonic() + max(timeout, 0.0)
        with self._cond:
            while True:
                self._release()
                if self._inbox or self._losses:
                    return True
                now = time.monotonic()
                if now >= deadline:
                    return False
                wake = deadline if not self._delayed else min(deadline, self._delayed[0][0])
                if self._cond.wait(wake - now):
                    return True

    # ------------------------------------------------------------------------------------------ liveliness

    def alive_neighbors(self) -> set[str]:
        with self._cond:
            return self._alive & set(self.neighbors)

    def done_neighbors(self) -> set[str]:
        with self._cond:
            return self._done & set(self.neighbors)

    def connected(self, neighbor: str) -> bool:
        """The neighbour's node is up and its subscriber matches what this robot publishes to it."""
        return neighbor in self.alive_neighbors() and all(
            self._publishers[(neighbor, kind)].matching_status for kind in _KINDS
        )

    def wait_for_neighbors(self, timeout: float, neighbors: Iterable[str] | None = None) -> set[str]:
        """Wait up to ``timeout`` [s] until every neighbour is :meth:`connected`; returns those that are."""
        wanted = set(self.neighbors if neighbors is None else neighbors)
        deadline = time.monotonic() + timeout
        while True:
            up = {n for n in wanted if self.connected(n)}
            if up == wanted or time.monotonic() >= deadline:
                return up
            with self._cond:
                self._cond.wait(min(0.05, max(deadline - time.monotonic(), 0.0)))

    def mark_done(self) -> None:
        """Tell the neighbours that this node has finished its last frame."""
        if self._done_token is None:
            self._done_token = self._session.liveliness().declare_token(f"{KEY_ROOT}/{self.team}/{self.robot}/done")

    def wait_until_done(self, timeout: float, neighbors: Sequence[str] | None = None) -> bool:
        """Wait up to ``timeout`` [s] until every live neighbour has finished (so that they got everything)."""
        deadline = time.monotonic() + timeout
        wanted = set(self.neighbors if neighbors is None else neighbors)
        with self._cond:
            while True:
                pending = (wanted & self._alive) - self._done
                if not pending:
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)

    # ------------------------------------------------------------------------------------------ stats

    def stats(self) -> dict:
        with self._cond:
            return {
                "bytes_sent": dict(self.bytes_sent),
                "messages_sent": dict(self.messages_sent),
                "bytes_received": self.bytes_received,
                "envelope_bytes_sent": self.envelope_bytes_sent,
                "messages_received": dict(self.messages_received),
                "rejected": dict(self.rejected),
                "lost": dict(self.lost),
            }

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            for entity in (self._token, self._done_token, self._liveliness, self._subscriber):
                if entity is not None:
                    entity.undeclare()
            for publisher in self._publishers.values():
                publisher.undeclare()
        finally:
            self._session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
