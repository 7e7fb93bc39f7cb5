"""``team``: the team's frame alignments estimated jointly, from the estimates neighbours share.

Robot i's smoother for neighbour j sees only what i and j observe together, so a pair that rarely co-observes
has a loose estimate, and a pair whose estimate went wrong has nothing to tell it so. But T_i^j is also

* the **reverse** of j's own estimate: ``T_i^j = inv(T_j^i)``, with covariance ``Ad(T_j^i) S_j^i Ad(T_j^i)^T``
  (the inverse of ``Y Exp(eta)`` is ``inv(Y) Exp(-Ad(Y) eta)``);
* the **composition** through any third robot k: ``T_i^j = T_k^j T_i^k`` (points from i's local frame into
  k's, then into j's), with covariance ``Ad(inv(B)) S_A Ad(inv(B))^T + S_B`` for ``A = T_k^j`` (k's shared
  estimate) and ``B = T_i^k`` (i's own): ``A Exp(a) B Exp(b) = A B Exp(Ad(inv(B)) a) Exp(b)``.

Each robot shares its estimates as it uses them, after this fusion, with its map shares
(:class:`~motlee_graph.transport.messages.AlignmentEntry`); a shared covariance grows by the sender's drift rate
until it is used. These *routes* share information with the direct estimate and with each other (the same
maps and detections feed both directions of a pair, and a shared estimate may already hold the receiver's
own), with a correlation nobody knows, so they are fused by **covariance intersection**: in the tangent space
at the first estimate, ``Y = w S_a^-1 + (1 - w) S_b^-1`` and ``x = Y^-1 (1 - w) S_b^-1 Log(inv(a) b)``, w in
[0, 1] minimising ``det Y^-1``; consistent for any correlation, and never more confident than the data allow.

The decision for one pair (:func:`team_estimate`), with ``agree(a, b)``: the squared Mahalanobis distance of
``Log(inv(a) b)`` under the sum of both covariances (a's mapped into the difference's tangent) is within
``chi2.ppf(p, 3)``:

1. the routes are clustered: from each route in turn, greedily, every route that agrees with the cluster's
   fusion joins it; the cluster with the most routes (then the smallest covariance) is the **consensus**;
2. a trusted direct estimate that agrees with the consensus is fused with it;
3. one that disagrees with a consensus of at least ``min_agreeing`` routes is the outlier: the pair takes the
   consensus and its smoother restarts there (two independent ways round the team agreeing against one
   estimate is what a wrong alignment looks like; with fewer, the direct estimate stands);
4. an untrusted direct estimate (no initial alignment, or not yet validated) is replaced by the consensus of
   trusted routes, and its smoother restarts there unless they agree; the tracker couples through it only
   with ``min_agreeing`` routes.

Peers are untrusted: a shared entry is validated on receipt (finite, bounded, positive definite, stamped no
later than its share) and used for ``max_age`` seconds at most. One sender alone cannot restart a trusted pair (its
route is one of ``min_agreeing``), nor move a trusted estimate beyond the consistency gate (a route that
disagrees is left out of the fusion), nor have the tracker couple through an untrusted one; and no restart
may contradict the pair's own association-free evidence.

Cost: O(n) routes per pair for a team of n robots, each a few 3x3 operations; the weight w is chosen on a grid
of :data:`WEIGHTS` (the optimum is flat, and a grid costs one batched determinant).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, replace
from typing import NamedTuple

import gtsam
import numpy as np
from scipy.stats import chi2

from ..config import TeamConfig
from ..geometry import adjoint, symmetrize
from ..io.messages import Pose
from ..transport.messages import AlignmentEntry, MapShare
from ..types import AlignmentEstimate

__all__ = [
    "Route",
    "TeamAlignment",
    "TeamDecision",
    "agree",
    "compose",
    "covariance_intersection",
    "invert",
    "team_estimate",
]

WEIGHTS = np.linspace(0.0, 1.0, 41)
"""The covariance-intersection weights tried."""


class Route(NamedTuple):
    """One estimate of T_i^j: ``transform``, its right-perturbation ``covariance`` (x y theta) and where it
    came from (``"reverse"``, the third robot's name, or a fusion's ``"a+b"``)."""

    transform: gtsam.Pose2
    covariance: np.ndarray
    via: str


class TeamDecision(NamedTuple):
    """What :func:`team_estimate` makes of one pair: the estimate to use (None: keep the direct one), whether
    the pair's smoother should restart there, and how many routes agreed on it."""

    route: Route | None
    restart: bool
    support: int


def invert(transform: gtsam.Pose2, covariance: np.ndarray) -> tuple[gtsam.Pose2, np.ndarray]:
    """``inv(T)`` and its right-perturbation covariance ``Ad(T) S Ad(T)^T``."""
    ad = adjoint(transform)
    return transform.inverse(), symmetrize(ad @ covariance @ ad.T)


def compose(
    a: gtsam.Pose2, covariance_a: np.ndarray, b: gtsam.Pose2, covariance_b: np.ndarray
) -> tuple[gtsam.Pose2, np.ndarray]:
    """``A B`` of two independent estimates, and its covariance ``Ad(inv(B)) S_A Ad(inv(B))^T + S_B``."""
    ad = adjoint(b.inverse())
    return a.compose(b), symmetrize(ad @ covariance_a @ ad.T + covariance_b)


def agree(a: Route, b: Route, gate: float) -> bool:
    """Whether two estimates of one alignment agree: with ``D = inv(a) b`` and ``xi = Log(D)``,
    ``xi^T (Ad(inv(D)) S_a Ad(inv(D))^T + S_b)^-1 xi <= gate`` (``inv(a Exp(u)) b Exp(v) =
    D Exp(-Ad(inv(D)) u) Exp(v)``: the difference's covariance in D's tangent)."""
    delta = a.transform.between(b.transform)
    ad = adjoint(delta.inverse())
    xi = gtsam.Pose2.Logmap(delta)
    try:
        d2 = float(xi @ np.linalg.solve(ad @ a.covariance @ ad.T + b.covariance, xi))
    except np.linalg.LinAlgError:
        return False
    return d2 <= gate


def covariance_intersection(a: Route, b: Route) -> Route:
    """The covariance intersection of two estimates of unknown correlation, in a's tangent space."""
    # b in a's tangent: a Exp(xi + v) to first order in its perturbation v (the estimates are close)
    xi = gtsam.Pose2.Logmap(a.transform.between(b.transform))
    info_a = np.linalg.inv(a.covariance)
    info_b = np.linalg.inv(b.covariance)
    infos = WEIGHTS[:, None, None] * info_a + (1.0 - WEIGHTS)[:, None, None] * info_b
    best = int(np.argmax(np.linalg.slogdet(infos)[1]))  # largest det Y is smallest det Y^-1
    weight = WEIGHTS[best]
    covariance = symmetrize(np.linalg.inv(infos[best]))
    step = covariance @ ((1.0 - weight) * info_b @ xi)
    return Route(a.transform.compose(gtsam.Pose2.Expmap(step)), covariance, f"{a.via}+{b.via}")


def _consensus(routes: list[Route], gate: float) -> tuple[Route, int]:
    """The largest greedy cluster of agreeing routes (then the smallest covariance) fused, and its size. A
    route already in a cluster seeds no other (it would gather much the same one), so when the routes agree
    this costs one pass."""
    order = sorted(routes, key=lambda r: np.linalg.slogdet(r.covariance)[1])
    best: tuple[int, float, Route] | None = None
    clustered: set[int] = set()
    for seed in range(len(order)):
        if seed in clustered:
            continue
        fused, members = order[seed], {seed}
        for index, route in enumerate(order):
            if index != seed and agree(fused, route, gate):
                fused = covariance_intersection(fused, route)
                members.add(index)
        clustered |= members
        score = (len(members), -np.linalg.slogdet(fused.covariance)[1])
        if best is None or score > best[:2]:
            best = (*score, fused)
        if 2 * len(members) > len(order):  # a majority: no other cluster can be larger
            break
    return best[2], int(best[0])


def team_estimate(direct: Route, trusted: bool, routes: list[Route], gate: float, min_agreeing: int) -> TeamDecision:
    """The pair's estimate from its direct one (``trusted`` by its own logic or not) and the team's routes
    (module docstring). An untrusted direct estimate restarts at the consensus only where they disagree, so
    that a smoother that already agrees keeps its window."""
    if not routes:
        return TeamDecision(None, False, 0)
    consensus, support = _consensus(routes, gate)
    if not trusted:
        return TeamDecision(consensus, not agree(direct, consensus, gate), support)
    if agree(direct, consensus, gate):
        return TeamDecision(covariance_intersection(direct, consensus), False, support)
    if support >= min_agreeing:
        return TeamDecision(consensus, True, support)
    return TeamDecision(None, False, support)


def _usable(covariance: np.ndarray | None) -> bool:
    return covariance is not None and bool(np.all(np.isfinite(covariance))) and np.linalg.eigvalsh(covariance)[0] > 0


@dataclass
class TeamStatistics:
    """Counts of what the team estimation did (for diagnostics and tests)."""

    fused: int = 0
    """Pair-frames whose estimate was fused with the team's routes."""
    replaced: int = 0
    """Pair-frames whose estimate was replaced by the team's consensus."""


class TeamAlignment:
    """Robot ``robot``'s view of the team's alignment estimates: the newest entries each neighbour shared, and
    the joint estimate of each of its own pairs (:meth:`refine`)."""

    def __init__(self, robot: str, config: TeamConfig):
        self.robot = robot
        self.config = config
        self.gate = float(chi2.ppf(config.consistency_probability, 3))
        self.stats = TeamStatistics()
        self._shared: dict[str, dict[str, AlignmentEntry]] = {}
        self._shares = 0  # bumped by every share received or forgotten (a cache key of refine)
        self._cache: dict[str, tuple] = {}

    def observe(self, share: MapShare) -> None:
        """Keep the alignment entries of a neighbour's (validated) map share, replacing its earlier ones."""
        self._shared[share.sender] = {entry.neighbor: entry for entry in share.alignments}
        self._shares += 1

    def forget(self, sender: str) -> None:
        """Drop what ``sender`` shared (it restarted, or was isolated)."""
        self._shared.pop(sender, None)
        self._shares += 1

    def _entry(self, sender: str, neighbor: str, stamp: float) -> Route | None:
        """``sender``'s trusted estimate of T_sender^neighbor grown to ``stamp``, if fresh enough."""
        entry = self._shared.get(sender, {}).get(neighbor)
        if entry is None or not entry.trusted or not 0.0 <= stamp - entry.stamp <= self.config.max_age:
            return None
        covariance = entry.covariance + entry.rate * (stamp - entry.stamp)
        return Route(entry.transform.to_gtsam(), covariance, sender)

    def routes(
        self, neighbor: str, stamp: float, own: Mapping[str, AlignmentEstimate], trusted: set[str] | None = None
    ) -> list[Route]:
        """Every estimate of T_robot^neighbor the team offers: the reverse of the neighbour's, and the
        compositions through each third robot k whose T_k^neighbor was shared and whose T_robot^k is trusted
        (``trusted``: those k, if known). Each covariance is positive definite: shares are validated on
        receipt, and a composition adds a positive semi-definite term to one."""
        if trusted is None:
            trusted = {k for k, estimate in own.items() if _trusted_direct(estimate)}
        out = []
        reverse = self._entry(neighbor, self.robot, stamp)
        if reverse is not None:
            transform, covariance = invert(reverse.transform, reverse.covariance)
            out.append(Route(transform, covariance, "reverse"))
        for k, estimate in own.items():
            if k == neighbor or k not in trusted:
                continue
            shared = self._entry(k, neighbor, stamp)
            if shared is not None:
                transform, covariance = compose(
                    shared.transform, shared.covariance, estimate.transform, estimate.tracker_covariance
                )
                out.append(Route(transform, covariance, k))
        return out

    def refine(
        self, stamp: float, own: Mapping[str, AlignmentEstimate], pairs: Collection[str] | None = None
    ) -> tuple[dict[str, AlignmentEstimate], dict]:
        """Each pair's estimate at ``stamp`` after :func:`team_estimate` (only the neighbours in ``pairs``, if
        given), and the restarts it asks for (neighbour -> :class:`Route`). Estimates that are not a
        smoother's (``smoothed`` False) pass unchanged."""
        refined = dict(own)
        restarts: dict[str, Route] = {}
        if not self.config.enabled:
            return refined, restarts
        usable = [k for k, estimate in own.items() if estimate.smoothed and _usable(estimate.tracker_covariance)]
        trusted = {k for k in usable if own[k].coupled}
        # the routes change only when an estimate or a share does (about once a second); in between, a fused
        # estimate is propagated like the smoother's own, its covariance growing at the pair's drift rate
        poses = tuple((k, own[k].transform.x(), own[k].transform.y(), own[k].transform.theta()) for k in usable)
        key = (self._shares, poses, tuple(sorted(trusted)))
        for neighbor in usable:
            if pairs is not None and neighbor not in pairs:
                continue
            estimate = own[neighbor]
            cached = self._cache.get(neighbor)
            if cached is not None and cached[0] == key and estimate.covariance_rate is not None:
                _, since, kept = cached
                if kept is not None:
                    grown = kept.covariance + estimate.covariance_rate * max(0.0, stamp - since)
                    refined[neighbor] = replace(kept, stamp=stamp, covariance=grown, tracker_covariance=grown)
                continue
            routes = self.routes(neighbor, stamp, own, trusted)
            direct = Route(estimate.transform, estimate.tracker_covariance, "direct")
            decision = team_estimate(direct, neighbor in trusted, routes, self.gate, self.config.min_agreeing)
            self._cache[neighbor] = (key, stamp, None)
            if decision.route is None:
                continue
            route = decision.route
            coupled = estimate.coupled or decision.support >= self.config.min_agreeing
            refined[neighbor] = replace(
                estimate,
                transform=route.transform,
                covariance=route.covariance,
                tracker_covariance=route.covariance,
                coupled=coupled,
            )
            self._cache[neighbor] = (key, stamp, refined[neighbor])
            if decision.restart:
                restarts[neighbor] = route
            if route.via.startswith("direct"):
                self.stats.fused += 1
            else:
                self.stats.replaced += 1
        return refined, restarts

    def entries(self, stamp: float, own: Mapping[str, AlignmentEstimate]) -> tuple[AlignmentEntry, ...]:
        """This robot's smoothed estimates ``own`` (as the tracker uses them: after :meth:`refine`), to share with
        its map share at ``stamp``."""
        out = []
        for neighbor, estimate in own.items():
            if not estimate.smoothed or not _usable(estimate.tracker_covariance) or estimate.covariance_rate is None:
                continue
            out.append(
                AlignmentEntry(
                    neighbor,
                    stamp,
                    Pose.from_gtsam(estimate.transform),
                    estimate.tracker_covariance,
                    estimate.covariance_rate,
                    trusted=estimate.coupled,
                )
            )
        return tuple(out)


def _trusted_direct(estimate: AlignmentEstimate) -> bool:
    """A smoother's estimate that its own trust logic relies on."""
    return estimate.smoothed and estimate.coupled and _usable(estimate.tracker_covariance)
