"""A node's guard against its neighbours' bad data: value and stamp checks, strikes and isolation.

Every message a node's transport delivers (already authenticated and decoded) passes :meth:`PeerGuard.admit`
before the frame barrier sees it. A message is *bad* when

* its values are unusable (:func:`~motlee_graph.transport.validation.message_problem`: non-finite, not
  symmetric, not positive (semi-)definite, out of bounds), or
* its stamp is more than ``node.stamp_window`` seconds from the node's current frame, or outside the log's
  span by as much (a Hello stamped far in the future once made a robot stop waiting for that neighbour for
  the rest of the run), or
* it would overflow the barrier's buffer of messages held for later frames (:class:`FrameInbox`).

A bad message is dropped, counted by reason, logged (the first 10 of each reason, then every 1000th), and is
a *strike* against its sender. After ``node.bad_message_limit`` strikes the sender is *isolated* for
``node.isolation_period`` seconds of log time: everything it sends is dropped (counted as ``isolated``) and
the barrier does not wait for it. Then it is heard again with no strikes. Log time (frame stamps), not wall
time, so that a run is reproducible whatever the timing. Only authenticated messages reach the guard: a
forger cannot get an honest robot isolated (with ``--insecure`` it can).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable

from ..transport.validation import message_problem

__all__ = ["PeerGuard"]

logger = logging.getLogger(__name__)

_LOG_FIRST = 10
_LOG_EVERY = 1000


class PeerGuard:
    """Robot ``robot``'s view of how its ``neighbors`` behave.

    ``span``: the first and last frame stamps of the log [s]; ``window`` [s], ``limit`` (strikes) and
    ``isolation`` [s] as in the module docstring.
    """

    def __init__(
        self,
        robot: str,
        neighbors: Iterable[str],
        span: tuple[float, float],
        *,
        window: float,
        limit: int,
        isolation: float,
    ):
        self.robot = robot
        self.neighbors = tuple(neighbors)
        self.span = span
        self.window = window
        self.limit = limit
        self.isolation = isolation
        self.rejected: Counter[str] = Counter()
        """Bad messages by reason (``bad values``, ``stamp out of window``, ``too many pending``), and
        ``isolated``: messages dropped because their sender was isolated."""
        self.strikes: Counter[str] = Counter()
        """Bad messages per neighbour since it was last isolated (or since the start)."""
        self.isolations: Counter[str] = Counter()
        """How many times each neighbour was isolated."""
        self._until: dict[str, float] = {}  # isolated neighbour -> log time its isolation ends

    def isolated(self, stamp: float | None) -> set[str]:
        """The neighbours isolated at log time ``stamp`` (None: before the first frame)."""
        if stamp is not None:
            for neighbor in [n for n, until in self._until.items() if stamp >= until]:
                del self._until[neighbor]
                logger.warning("%s: hearing %s again (isolation over at %.6f)", self.robot, neighbor, stamp)
        return set(self._until)

    def admit(self, message, stamp: float | None) -> bool:
        """Whether to let ``message`` through to the barrier at the current frame's ``stamp``; a bad one
        is counted, logged and struck against its sender."""
        sender = message.sender
        if sender in self.isolated(stamp):
            self.rejected["isolated"] += 1
            return False
        problem = message_problem(message)
        if problem is not None:
            self.strike(sender, stamp, "bad values", f"{type(message).__name__}: {problem}")
            return False
        problem = self._stamp_problem(message.stamp, stamp)
        if problem is not None:
            self.strike(sender, stamp, "stamp out of window", f"{type(message).__name__}: {problem}")
            return False
        return True

    def _stamp_problem(self, value: float, stamp: float | None) -> str | None:
        first, last = self.span
        if not first - self.window <= value <= last + self.window:
            return f"stamp {value:.6f} is outside the log's frames {first:.6f}-{last:.6f} by more than {self.window} s"
        if stamp is not None and abs(value - stamp) > self.window:
            return f"stamp {value:.6f} is more than {self.window} s from the current frame {stamp:.6f}"
        return None

    def strike(self, sender: str, stamp: float | None, reason: str, detail: str) -> None:
        """Count a bad message of ``sender``; isolate it at the ``limit``-th."""
        self.rejected[reason] += 1
        count = self.rejected[reason]
        if count <= _LOG_FIRST or count % _LOG_EVERY == 0:
            logger.warning(
                "%s rejected a message from %s: %s: %s (%d so far)", self.robot, sender, reason, detail, count
            )
        if sender not in self.neighbors:
            return
        self.strikes[sender] += 1
        if self.strikes[sender] >= self.limit and self.isolation > 0:
            start = self.span[0] if stamp is None else stamp
            self._until[sender] = start + self.isolation
            self.strikes[sender] = 0
            self.isolations[sender] += 1
            logger.warning(
                "%s: isolating %s for %.1f s of the log after %d bad messages (last: %s: %s)",
                self.robot,
                sender,
                self.isolation,
                self.limit,
                reason,
                detail,
            )
