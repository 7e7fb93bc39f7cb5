"""The frame barrier of a networked robot: which arriving message belongs to which frame.

A robot node runs its frames in the log's order. In frame k (stamp ``s_k``) it publishes its messages, then
waits for the TrackExchange of every neighbour for ``s_k``, up to ``config.node.frame_deadline`` seconds,
and fuses what it has. :class:`FrameInbox` sorts what arrives (stamps match within 1 ms, as in the log spec):

* a **TrackExchange** for ``s_k`` goes into frame k (a second one from the same sender is a duplicate:
  counted, dropped); one for an **earlier** stamp is *late*: counted and dropped, never applied to another
  frame; one for a **later** stamp is *early* (the sender is a frame ahead): buffered until that frame.
* a **MapShare** or **Hello** is applied in the first frame whose stamp is not before its own: one stamped in
  the future of the current frame is held until then (as in the in-process replay, where robot j's map of
  frame k reaches robot i in frame k), an older one is applied now (a map is stamped, and its landmarks
  carry their own ``last_seen``, so a late map is still valid information; a late Hello still means "drop
  that robot's track-id mappings and share your map").

When to stop waiting (:meth:`FrameInbox.ready`): a neighbour is *settled* for frame k when its exchange for
``s_k`` is in, when the transport reported it lost (fault injection), or when anything newer from it has
arrived: a transport delivers each sender's messages in order (one Zenoh subscriber per robot, one link per
pair), so nothing for ``s_k`` can follow a message stamped after it. The same ordering is why a node publishes
its map share and hello *before* its exchanges: when the exchange of frame k is in, so is the map of frame k.
Neighbours that are not alive (no liveliness token, e.g. crashed) are not waited for. Liveliness is no
substitute for a message, though: Zenoh sends declarations (tokens) at a higher priority than data, so a
token may overtake the messages sent before it.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence

from ..transport.base import Transport
from ..transport.messages import Hello, MapShare, TrackExchange
from .peers import PeerGuard

__all__ = ["BarrierTransport", "FrameInbox", "message_kind"]

logger = logging.getLogger(__name__)

_TOLERANCE = 1e-3


def message_kind(message) -> str:
    """The transport's name for a message type: ``tracks``, ``map`` or ``hello``."""
    if isinstance(message, TrackExchange):
        return "tracks"
    if isinstance(message, MapShare):
        return "map"
    if isinstance(message, Hello):
        return "hello"
    raise TypeError(f"not a robot message: {type(message).__name__}")


class FrameInbox:
    """Robot ``robot``'s incoming messages, sorted into frames; ``neighbors`` in scenario order.

    ``max_pending``: at most this many messages per sender are kept for later (early exchanges, map shares
    and hellos not yet applied); :meth:`add` refuses more, so a flood of future-stamped messages cannot grow
    memory without bound."""

    def __init__(self, robot: str, neighbors: Sequence[str], tolerance: float = _TOLERANCE, max_pending: int = 10_000):
        self.robot = robot
        self.neighbors = tuple(neighbors)
        self.tolerance = tolerance
        self.max_pending = max_pending
        self._pending: Counter[str] = Counter()  # per sender: early exchanges and held messages
        self.stamp: float | None = None
        self._exchanges: dict[str, TrackExchange] = {}
        self._early: dict[str, list[TrackExchange]] = defaultdict(list)
        self._held: list = []  # map shares and hellos, applied once the frame reaches their stamp
        self._lost: set[str] = set()  # neighbours whose exchange for this frame was lost (fault injection)
        self._early_lost: dict[str, list[float]] = defaultdict(list)
        self._newest: dict[str, float] = {}  # newest stamp seen from each neighbour (any message)
        self.late: Counter[str] = Counter()
        self.early: Counter[str] = Counter()
        self.duplicates: Counter[str] = Counter()
        self.lost: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        """Per sender, messages refused because it had ``max_pending`` waiting."""

    # ------------------------------------------------------------------------------------------ frames

    def open_frame(self, stamp: float) -> None:
        """Start the frame at ``stamp``: buffered exchanges and losses for it move in, older ones are late."""
        if self.stamp is not None and stamp < self.stamp - self.tolerance:
            raise ValueError(f"{self.robot}: frame {stamp} is older than the previous frame {self.stamp}")
        self.stamp = stamp
        self._exchanges = {}
        self._lost = set()
        for sender in list(self._early):
            keep = []
            for message in self._early[sender]:
                where = self._where(message.stamp)
                if where == 0:
                    self._put(message)
                elif where < 0:
                    self._late(message)
                else:
                    keep.append(message)
            self._pending[sender] -= len(self._early[sender]) - len(keep)
            self._early[sender] = keep
        for sender, stamps in self._early_lost.items():
            if any(abs(s - stamp) <= self.tolerance for s in stamps):
                self._lost.add(sender)
            self._early_lost[sender] = [s for s in stamps if s > stamp + self.tolerance]

    def _where(self, stamp: float) -> int:
        """-1 before the current frame, 0 in it, 1 after it."""
        if stamp < self.stamp - self.tolerance:
            return -1
        if stamp > self.stamp + self.tolerance:
            return 1
        return 0

    # ------------------------------------------------------------------------------------------ arrivals

    def add(self, message) -> bool:
        """One message delivered by the transport (already checked: a neighbour's, addressed here). False
        when it is refused because its sender already has ``max_pending`` messages waiting."""
        if self.stamp is None:
            raise RuntimeError(f"{self.robot}: open_frame() before add()")
        sender = message.sender
        exchange = isinstance(message, TrackExchange)
        where = self._where(message.stamp)
        if (not exchange or where > 0) and self._pending[sender] >= self.max_pending:
            self.refused[sender] += 1
            return False
        self.received[message_kind(message)] += 1
        self._newest[sender] = max(self._newest.get(sender, message.stamp), message.stamp)
        if not exchange:
            self._held.append(message)
            self._pending[sender] += 1
        elif where < 0:
            self._late(message)
        elif where > 0:
            self.early[sender] += 1
            self._early[sender].append(message)
            self._pending[sender] += 1
        else:
            self._put(message)
        return True

    def add_loss(self, sender: str, kind: str, stamp: float) -> None:
        """The transport lost (by fault injection) the ``kind`` message of ``sender`` for ``stamp``."""
        self._newest[sender] = max(self._newest.get(sender, stamp), stamp)
        self.lost[kind] += 1
        if kind != "tracks" or self.stamp is None:
            return
        where = self._where(stamp)
        if where == 0:
            self._lost.add(sender)
        elif where > 0:
            self._early_lost[sender].append(stamp)

    def _put(self, message: TrackExchange) -> None:
        if message.sender in self._exchanges:
            self.duplicates[message.sender] += 1
            logger.warning(
                "%s: dropped a duplicate exchange from %s for stamp %.6f", self.robot, message.sender, message.stamp
            )
            return
        self._exchanges[message.sender] = message

    def _late(self, message: TrackExchange) -> None:
        self.late[message.sender] += 1
        logger.info(
            "%s: dropped a late exchange from %s for stamp %.6f (current frame %.6f; %d late from it so far)",
            self.robot,
            message.sender,
            message.stamp,
            self.stamp,
            self.late[message.sender],
        )

    # ------------------------------------------------------------------------------------------ barrier

    def settled(self, neighbor: str) -> bool:
        """Nothing more for this frame can come from ``neighbor``."""
        if neighbor in self._exchanges or neighbor in self._lost:
            return True
        newest = self._newest.get(neighbor)
        return newest is not None and newest > self.stamp + self.tolerance

    def ready(self, waiting_for: Iterable[str]) -> bool:
        """Every neighbour in ``waiting_for`` is settled for the current frame."""
        return all(self.settled(n) for n in waiting_for)

    def missing(self, waiting_for: Iterable[str]) -> list[str]:
        return [n for n in waiting_for if not self.settled(n)]

    def take(self) -> list:
        """What to deliver to the robot in the current frame: the exchanges for it, in scenario order of the
        senders, then the map shares and hellos whose stamp has come, oldest first."""
        order = {name: i for i, name in enumerate(self.neighbors)}
        exchanges = [self._exchanges[n] for n in sorted(self._exchanges, key=lambda n: order.get(n, len(order)))]
        self._exchanges = {}
        due = [m for m in self._held if m.stamp <= self.stamp + self.tolerance]
        self._held = [m for m in self._held if m.stamp > self.stamp + self.tolerance]
        self._pending.subtract(m.sender for m in due)
        due.sort(key=lambda m: (m.stamp, order.get(m.sender, len(order))))
        return exchanges + due

    def has_exchange(self, neighbor: str) -> bool:
        return neighbor in self._exchanges

    @property
    def newest(self) -> dict[str, float]:
        """The newest stamp heard from each neighbour."""
        return dict(self._newest)


class BarrierTransport(Transport):
    """A network transport behind the frame barrier, as the :class:`~motlee_graph.team.Team` of one robot sees it.

    ``network`` is the robot's network transport (e.g. :class:`~motlee_graph.transport.zenoh.ZenohTransport`:
    ``publish``, ``drain()``, ``drain_losses()``, ``wait``, ``alive_neighbors``). The frame's messages are held
    until :meth:`drain`, which publishes them (map shares and hellos before exchanges, see the module docstring)
    and then waits up to ``deadline`` [s] for every live neighbour to be settled for the frame.
    """

    def __init__(
        self,
        network,
        robot: str,
        neighbors: Sequence[str],
        deadline: float,
        guard: PeerGuard | None = None,
        max_pending: int = 10_000,
    ):
        self.network = network
        self.inbox = FrameInbox(robot, neighbors, max_pending=max_pending)
        self.deadline = deadline
        self.guard = guard
        """Checks every arriving message first (:class:`~motlee_graph.runtime.peers.PeerGuard`); None: none."""
        self.misses: Counter[str] = Counter()
        """Per neighbour, the frames whose deadline expired without its exchange."""
        self.barrier_seconds = 0.0
        """Time [s] spent waiting at the barrier."""
        self.held: list = []
        """Messages that arrived before the first frame (a restarted node): added to the next frame opened."""
        self._outgoing: list = []

    def open_frame(self, stamp: float) -> None:
        self.inbox.open_frame(stamp)
        for message in self.held:
            self._add(message)
        self.held = []

    def publish(self, message) -> None:
        self._outgoing.append(message)

    def drain(self, robot: str) -> list:
        for message in sorted(self._outgoing, key=lambda m: isinstance(m, TrackExchange)):
            self.network.publish(message)
        self._outgoing = []
        tic = time.monotonic()
        deadline = tic + self.deadline
        while True:
            self._pump()
            # a finished neighbour is still waited for: its last exchange may be behind its "done" token
            # (Zenoh sends declarations at a higher priority than data)
            waiting = self.network.alive_neighbors()
            if self.guard is not None:
                waiting -= self.guard.isolated(self.inbox.stamp)
            if self.inbox.ready(waiting):
                break
            now = time.monotonic()
            if now >= deadline:
                self._missed(self.inbox.missing(waiting))
                break
            self.network.wait(deadline - now)
        self.barrier_seconds += time.monotonic() - tic
        return self.inbox.take()

    def _pump(self) -> None:
        for message in self.network.drain():
            self._add(message)
        for sender, kind, stamp in self.network.drain_losses():
            self.inbox.add_loss(sender, kind, stamp)

    def admit(self, message) -> bool:
        """The guard's verdict on ``message`` at the current frame (True without a guard)."""
        return self.guard is None or self.guard.admit(message, self.inbox.stamp)

    def _add(self, message) -> None:
        if not self.admit(message):
            return
        if not self.inbox.add(message) and self.guard is not None:
            detail = f"{message_kind(message)} for stamp {message.stamp:.6f}: {self.inbox.max_pending} already held"
            self.guard.strike(message.sender, self.inbox.stamp, "too many pending", detail)

    def _missed(self, neighbors: Iterable[str]) -> None:
        for neighbor in neighbors:
            self.misses[neighbor] += 1
            if self.misses[neighbor] <= 10 or self.misses[neighbor] % 100 == 0:
                logger.warning(
                    "%s: no exchange from %s for stamp %.6f within %.3f s (%d frames so far)",
                    self.inbox.robot,
                    neighbor,
                    self.inbox.stamp,
                    self.deadline,
                    self.misses[neighbor],
                )
