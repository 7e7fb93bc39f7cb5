"""``trust``: whether the estimate of T_i^j may be relied on, and the relocalisation that replaces a wrong one.

Frames and units: T_i^j maps points from robot i's local frame into j's [m, rad]; stamps [s]; a period is
one smoother state. The state machine:

* **Validated**: confirmed by association-free evidence: at a check, the estimate explains
  ``validation_min_support`` pairs of the concurrent-detection window (mutual nearest neighbours within
  ``relocalization_threshold``; a *doubted* estimate, below, only if moreover nothing could be much better
  supported); or ``validation_map_pairs`` landmarks of the two maps are mutual nearest neighbours within
  ``validation_map_distance``; or a relocalisation; or, unless doubted, its uncertainty
  ``projected_sigma() <= validation_sigma`` (the largest standard deviation of where the estimate maps the
  pair's recent co-visible detections). Only then are correspondences from the tracker's
  own associations used: made under a loose prior they can be wrong and would pull the estimate along.
  Validation **lapses** when the estimate's uncertainty at the pair's recent co-visible detections grows past
  ``validation_lapse_sigma`` (a while without correspondences): then neither the tracker's pairs nor
  registered ones are used until association-free evidence validates it again.
* **Checks** (every ``relocalization_check_periods``): when the estimate explains fewer than
  ``relocalization_min_support`` pairs and ``relocalization_ratio`` times its support is below the pairs
  possible, RANSAC (:func:`~.relocalization.ransac_concurrent`) searches for an alignment far better
  supported. Its winner is **credible** (:meth:`AlignmentTrust._credible`) if it explains
  ``max(validation_min_support, ratio * support)`` pairs, not fewer landmark pairs than the estimate, and,
  against an unvalidated estimate unless the landmark maps agree with it, ratio times the estimate's
  simultaneous stamps (two pairs at once). A credible winner with ``relocalization_min_support`` pairs,
  ``relocalization_min_simultaneous`` simultaneous stamps (or agreeing maps) and ratio times the pairs of its
  best chance fit (the same search on the window with the neighbour's detections shifted by half the window in
  time, where every fit is chance: in a crowd that finds tens of pairs, among a few people none; agreeing maps
  pass without it) and ratio times the pairs of its
  runner-up (the best alignment of the other pairs, if that one has ``relocalization_runner_up_simultaneous``
  simultaneous stamps or agreeing maps and is distinct: two people
  walking side by side fit the 180-degree swap too; a runner-up that moves the window's detections by at most
  twice ``relocalization_threshold`` is the winner drifted over the window) is a **candidate**, unless it
  would replace a validated estimate by a far alternative with less support than established it
  (:meth:`AlignmentTrust._displaces_established`: beyond the estimate's covariance, detections moved by more
  than four times ``relocalization_threshold``, and fewer than ``relocalization_established_ratio`` times the
  most window pairs the estimate explained since it was placed). A candidate is adopted at the next check
  only if the detections that arrived since support it too (``relocalization_confirm_support`` pairs and
  ratio times the estimate's support on them); then the smoother restarts there with the prior
  ``relocalization_sigma_*``. Before the first check, the **startup search** runs on every frame whose window
  contradicts the prior.
* **Contested**: the last search found a credible winner. **Doubted**: not validated, and contested, or
  another pair of the same robot is contested now or was relocalised from its prior far beyond the prior's
  covariance (:class:`PriorEvidence`): the scenario does not say how good its ``initial_alignment`` is, and
  the prior's sigma (``smoother.prior_sigma_*``) may be far too small. A doubted estimate registers no
  detection pairs (gated under it, they would shrink its covariance and "validate" it) and is not coupled.
* **Trusted** (the tracker couples its tracks through the estimate): located, no candidate waits, and
  validated or **uncontested** (``couple_before_validation``, a check has run, not doubted).
  **Provisional** (the tracker may show the neighbour's unfused tracks): an ``initial_alignment``, at most one
  check so far, no candidate, and the startup search did not find the prior contradicted.
* **Located**: the estimate has a place to start from: an ``initial_alignment``, or a relocalisation. Without
  an initial alignment the estimate starts at the identity with the unknown prior (metres and tens of degrees
  wide), and until the first relocalisation nothing local may move it: not the registered detection pairs
  (under such a prior any lone pair is "unambiguous"), not ICP between the landmark maps (seeded at the
  identity it locks onto whichever cones lie near), not the map validation (a few cones agree somewhere by
  chance), not the tracker's pairs. Only the association-free search over the concurrent detections places it;
  meanwhile it is not trusted and the tracker fuses nothing of the neighbour's.

On the bundled logs (exact initial alignments, all validated at the first check) no estimate is contested
or doubted before it is validated, so their outputs do not depend on those two states.
"""

from __future__ import annotations

import logging
import math
import zlib
from typing import TYPE_CHECKING

import gtsam
import numpy as np
from scipy.stats import chi2

from ..config import TrustConfig
from ..geometry import pose_jacobians, rotation, transform_points
from .correspondences import LandmarkPairs
from .relocalization import ConcurrentWindow, Hypothesis, concurrent_support, ransac_concurrent, refine_on_inliers
from .smoother import AlignmentSmoother, pose_sigmas

if TYPE_CHECKING:
    from .graph import GraphStatistics

__all__ = ["AlignmentTrust", "PriorEvidence"]

logger = logging.getLogger(__name__)


class PriorEvidence:
    """What the aligners of one robot i have learnt about their initial alignments. The priors of i's pairs
    share i's own error (``T_i^j = inv(B_j) B_i``, each base pose B with its own error), so evidence against
    one makes the others doubtful: none of them is then coupled, registered under or validated by its own
    covariance before association-free evidence (a check's support, the landmark maps, a relocalisation)
    confirms it. The evidence: a pair's prior is contested now (a credible alternative, see
    :meth:`AlignmentTrust._credible`; this lapses with the contest, since among many people chance alignments
    come and go), or a pair was relocalised from its prior far beyond the prior's covariance (this stays)."""

    def __init__(self):
        self._contested: set[object] = set()
        self.relocalised_far = False

    def contest(self, pair: object, contested: bool) -> None:
        """Record whether ``pair`` (its :class:`AlignmentTrust`) is contested now."""
        if contested:
            self._contested.add(pair)
        else:
            self._contested.discard(pair)

    def doubts(self) -> bool:
        """Whether any prior of this robot is contested now, or was relocalised far."""
        return self.relocalised_far or bool(self._contested)


class AlignmentTrust:
    """Validation, relocalisation checks and candidates, and the coupling policy of one pair (i, j)."""

    def __init__(
        self,
        config: TrustConfig,
        smoother: AlignmentSmoother,
        landmarks: LandmarkPairs,
        stats: GraphStatistics,
        *,
        prior_known: bool,
        evidence: PriorEvidence | None = None,
    ):
        """``evidence`` is shared by the aligners of one robot (a pair of its own without it)."""
        self.config = config
        self._smoother = smoother
        self._landmarks = landmarks
        self._stats = stats
        self._prior_known = prior_known
        self.window = ConcurrentWindow(config.relocalization_window)
        """The concurrent detections of both robots that the checks register (association-free)."""
        self._rng = np.random.default_rng(zlib.crc32(smoother.name.encode()))
        self._validated = False
        self._candidate: tuple[Hypothesis, float] | None = None  # and the newest stamp it was found on
        self._last_check = -(10**9)
        self._last_search = -(10**9)
        self._prior_contradicted = False
        self._lapsed = False  # a validation lapsed and has not been regained
        self._validated_sigma = 0.0  # projected_sigma() when last validated
        self._located = prior_known
        self._contested = False  # the last search found a credible alternative (see _credible)
        self._established = 0  # the most window pairs the estimate explained since it was placed (see _search)
        self._evidence = evidence if evidence is not None else PriorEvidence()

    @property
    def located(self) -> bool:
        """Whether the estimate has a place to start from: an ``initial_alignment`` or a relocalisation (see the
        module docstring); until then only the relocalisation search may move it."""
        return self._located

    @property
    def validated(self) -> bool:
        """Whether the estimate has been validated (as last found by :meth:`is_validated` or a check)."""
        return self._validated

    @property
    def candidate(self) -> Hypothesis | None:
        """The better-supported alignment waiting for confirmation, if any."""
        return None if self._candidate is None else self._candidate[0]

    def is_validated(self) -> bool:
        """Whether the estimate is trusted enough for correspondences that come from the tracker's own
        associations. Without a waiting candidate or a contest, an uncertainty below ``validation_sigma`` (or
        relocalisation off) validates it: under a contested estimate that uncertainty comes from pairs gated
        under the estimate itself, so it cannot vouch for it. It lapses when the uncertainty has grown past
        ``validation_lapse_sigma``. Both are the largest standard deviation of where the estimate maps the
        pair's recent co-visible detections (:meth:`projected_sigma`)."""
        cfg = self.config
        if self._validated and cfg.validation_lapse_sigma is not None:
            if self.projected_sigma() > max(cfg.validation_lapse_sigma, self._validated_sigma):
                self._validated = False
                self._lapsed = True
                self._stats.lapses += 1
                logger.info("%s: validation lapsed (the estimate's uncertainty has grown)", self._smoother.name)
        if not self._validated and self._candidate is None and self._located and not self._doubted():
            self._validated = self.projected_sigma() <= cfg.validation_sigma or not cfg.relocalization
            self._regained()
        return self._validated

    def _regained(self) -> None:
        """After a validation: a lapse is over, and the next one needs the uncertainty to grow beyond what the
        evidence validated it at (else a check that validates it at 0.6 m would lapse it again at once)."""
        if self._validated:
            self._lapsed = False
            self._validated_sigma = self.projected_sigma()

    def projected_sigma(self) -> float:
        """[m] The largest standard deviation of ``J Sigma J^T`` (J = d(X p)/dX) at p, the mean of i's detections
        in the concurrent window (i's origin without any): how far off the estimate may place what both see."""
        smoother = self._smoother
        jac = pose_jacobians(rotation(smoother.transform.theta()), self.window.own_centre()[None])[0]
        return math.sqrt(max(np.linalg.eigvalsh(jac @ smoother.covariance @ jac.T)[-1], 0.0))

    def trusted(self) -> bool:
        """Whether the tracker may couple its tracks through the estimate."""
        return self._located and self._candidate is None and (self.is_validated() or self._uncontested())

    def provisional(self) -> bool:
        """Whether the tracker may report, unfused, the neighbour's tracks it does not fuse
        (``provisional_before_check``): with an ``initial_alignment``, until the second relocalisation check,
        while no candidate waits, and unless the startup search has found the prior contradicted by the
        concurrent detections."""
        return (
            self.config.provisional_before_check
            and self._prior_known
            and self._last_check <= 1
            and self._candidate is None
            and not self._prior_contradicted
        )

    def may_register(self) -> bool:
        """Whether unassociated co-visible detections may be paired under the estimate: located, validated
        (or ``register_before_validation``, no contest and no lapsed validation) and no candidate waiting."""
        if not self._located:
            return False
        if self.is_validated():
            return self._candidate is None
        return (
            self.config.register_before_validation
            and self._candidate is None
            and not self._doubted()
            and not self._lapsed
        )

    def _uncontested(self) -> bool:
        """Whether the tracker may already use the (unvalidated) prior: ``couple_before_validation`` is on,
        a relocalisation check has run, no better-supported alignment is waiting for confirmation, and the
        last search found no credible alternative."""
        waiting = self._candidate is not None or self._doubted()
        return self.config.couple_before_validation and self._last_check >= 1 and not waiting

    def _doubted(self) -> bool:
        """Whether the (unvalidated) estimate is in doubt: the last search found a credible alternative to it,
        or to another prior of this robot (:class:`PriorEvidence`)."""
        return not self._validated and (self._contested or (self._prior_known and self._evidence.doubts()))

    def validate_with_maps(self) -> None:
        """Association-free evidence from the latest landmark maps: enough landmarks agree under the (located)
        estimate."""
        if not self._validated and self._located:
            self._validated = self._maps_agree(self._smoother.transform)
            self._regained()

    def permits(self, transform) -> bool:
        """Whether the association-free evidence favours replacing the estimate by ``transform`` (an estimate
        made elsewhere, :mod:`.team`): it explains more pairs of the concurrent-detection window (within
        ``relocalization_threshold``) or agrees with more landmarks of the latest maps, and no fewer of the
        other. Routes through other robots can share a wrong relocalisation (one robot's data feeds all its
        pairs), so the team moves a pair only where the pair's own evidence supports the move."""
        current = self._smoother.transform
        candidates = self.window.pairs()
        threshold = self.config.relocalization_threshold
        support = (candidates.support(transform, threshold), candidates.support(current, threshold))
        maps = (0, 0)
        if self._landmarks.maps is not None:
            maps = (self._landmarks.agreement(transform), self._landmarks.agreement(current))
        return support[0] >= support[1] and maps[0] >= maps[1] and (support[0] > support[1] or maps[0] > maps[1])

    def adopted(self) -> None:
        """The smoother restarted at the team's estimate (:meth:`permits` allowed it): without an initial
        alignment, the estimate is now placed if the window's pairs (``validation_min_support``) or the maps
        confirm it, as a relocalisation would."""
        if self._located:
            return
        support = self.window.pairs().support(self._smoother.transform, self.config.relocalization_threshold)
        maps = self._landmarks.maps is not None and self._maps_agree(self._smoother.transform)
        self._located = support >= self.config.validation_min_support or maps

    # ------------------------------------------------------------------------------------------ relocalisation

    def observe(self, stamp: float, own: np.ndarray, neighbor: np.ndarray) -> None:
        """Both robots' detections at ``stamp`` (i's frame, j's frame), for the window; before the first check
        (``relocalization_startup_search``), the check's test on this window, and a search when the prior is
        contradicted: a winner waits, as the candidate, for the first check to confirm it."""
        cfg = self.config
        if not cfg.relocalization:
            return
        self.window.append(stamp, own, neighbor)
        if not cfg.relocalization_startup_search or self._last_check >= 1 or self._candidate is not None:
            return
        candidates = self.window.pairs()
        possible = candidates.possible
        if possible < cfg.relocalization_min_support:
            return
        current_support = self._support_now(candidates)
        if self._beyond_improvement(current_support, possible):
            return
        self._prior_contradicted = True
        self._search(candidates, current_support)

    def check(self, k: int, t_k: float) -> bool:
        """The check of period k (state time t_k [s]): whether the smoother was restarted at X_k because the
        concurrent detections support another alignment far better."""
        cfg = self.config
        if not cfg.relocalization or k - self._last_check < cfg.relocalization_check_periods:
            return False
        self._last_check = k
        candidates = self.window.pairs()
        possible = candidates.possible
        if possible < min(cfg.relocalization_min_support, cfg.validation_min_support):
            return False
        current_support = self._support_now(candidates)
        self._established = max(self._established, current_support)
        beyond = self._beyond_improvement(current_support, possible)
        if current_support >= cfg.validation_min_support and (beyond or not self._doubted()):
            # association-free evidence confirms the current estimate; a doubted one, only if nothing could
            # be much better supported (a few pairs near the rotation centre agree under a wrong heading)
            self._validated = True
            self._regained()
        if beyond:
            self._candidate = None  # the current estimate is supported, or nothing could be much better
            self._set_contested(False)
            return False
        best = self._confirm_candidate(current_support, candidates)
        if best is None:
            if k - self._last_search >= cfg.relocalization_search_periods:
                self._last_search = k
                self._search(candidates, current_support)
            if cfg.relocalization_confirm_support or self._candidate is None:
                return False
            best, _ = self._candidate  # adopted without waiting for new data
            self._candidate = None
        self._relocalize(k, t_k, best, current_support)
        return True

    def _relocalize(self, k: int, t_k: float, best: Hypothesis, current_support: int) -> None:
        cfg = self.config
        smoother = self._smoother
        logger.info(
            "%s: relocalising at %.1f s: support %d (rms %.2f m, %d simultaneous) against %d now",
            smoother.name,
            t_k - smoother.t0,
            best.support,
            best.rms,
            best.simultaneous,
            current_support,
        )
        if self._prior_known and not self._stats.relocalizations and self._beyond_covariance(best.transform, t_k):
            # the first jump away from the prior, beyond its covariance, is evidence against the robot's priors
            self._evidence.relocalised_far = True
        sigmas = pose_sigmas(cfg.relocalization_sigma_translation, cfg.relocalization_sigma_heading_deg)
        smoother.restart(k, t_k, best.transform, np.diag(sigmas**2))
        self._established = best.support
        self._validated = self._located = True
        self._set_contested(False)
        self._regained()
        self._stats.relocalizations += 1

    def _beyond_covariance(self, transform: gtsam.Pose2, stamp: float) -> bool:
        """Whether ``transform`` lies beyond the estimate's covariance at ``stamp``: the squared Mahalanobis
        distance of ``xi = Log(inv(X) T)`` under Sigma_i^j(stamp) exceeds ``chi2.ppf(consistency_probability,
        3)`` (a jump, not the drift the random walk allows)."""
        smoother = self._smoother
        jump = gtsam.Pose2.Logmap(smoother.transform.between(transform))
        nees = float(jump @ np.linalg.solve(smoother.covariance_at(stamp), jump))
        return nees > chi2.ppf(smoother.config.consistency_probability, 3)

    def _displaces_established(self, best: Hypothesis) -> bool:
        """Whether ``best`` may replace a validated estimate: unless it lies within the estimate's covariance
        (drift), it must explain ``relocalization_established_ratio`` times the most window pairs the estimate
        explained at a check since it was placed (or the support of the relocalisation that placed it). A
        validated estimate that explains nothing now has usually lost sight of the objects the robots shared,
        not its truth; a chance fit of other people's walks (a 180-degree swap of two robots' views) must
        then be supported as well as the estimate once was."""
        ratio = self.config.relocalization_established_ratio
        if not self._validated or not ratio or best.support >= ratio * self._established:
            return True
        if self._moved(self._smoother.transform, best.transform) <= 4.0 * self.config.relocalization_threshold:
            return True  # a correction of the drift: it moves the detections by a few inlier distances at most
        return not self._beyond_covariance(best.transform, self.window.newest_stamp)

    def _set_contested(self, contested: bool) -> None:
        self._contested = contested
        if self._prior_known:
            self._evidence.contest(self, contested)

    def _support_now(self, candidates) -> int:
        """The current estimate's support over ``candidates``; none before it is located (the identity it
        starts from is no hypothesis, and a candidate near it must not have to beat it)."""
        if not self._located:
            return 0
        return candidates.support(self._smoother.transform, self.config.relocalization_threshold)

    def _beyond_improvement(self, current_support: int, possible: int) -> bool:
        """Whether no alignment could be much better supported than the current one: it explains
        ``relocalization_min_support`` pairs, or ``relocalization_ratio`` times its support reaches the
        ``possible`` pairs of the window."""
        cfg = self.config
        supported = current_support >= cfg.relocalization_min_support
        return supported or current_support * cfg.relocalization_ratio >= possible

    def _search(self, candidates, current_support: int) -> None:
        """Search (RANSAC) for an alignment that explains the window's concurrent detections far better than
        the current one; a winner becomes the candidate that :meth:`_confirm_candidate` tests on new data."""
        cfg = self.config
        best = ransac_concurrent(candidates, cfg.relocalization_threshold, cfg.relocalization_iterations, self._rng)
        self._set_contested(best is not None and self._credible(best, current_support, candidates))
        if not self._contested or best.support < cfg.relocalization_min_support:
            return
        if not self._simultaneous_or_maps(best):
            return  # one object's walk, and no landmarks to tell it from another object's
        if not self._displaces_established(best):
            logger.debug(
                "%s: alternative (support %d) short of the established %d",
                self._smoother.name,
                best.support,
                self._established,
            )
            return
        if not self._beats_chance(best):
            return
        runner_up = best.runner_up
        rival = runner_up is not None and self._distinct(best, runner_up)
        if rival and self._simultaneous_or_maps(runner_up, cfg.relocalization_runner_up_simultaneous):
            if best.support < cfg.relocalization_ratio * runner_up.support:
                return  # another alignment, as credible, pairs other detections almost as well: wait for more
        self._candidate = (best, self.window.newest_stamp)  # confirmed on detections after the newest used

    def _beats_chance(self, best: Hypothesis) -> bool:
        """Whether ``best`` explains ``relocalization_ratio`` times the pairs of the best chance fit: the same
        search on the window with the neighbour's detections shifted by half the window in time
        (:meth:`~.relocalization.ConcurrentWindow.decorrelated_pairs`), where no alignment is right. In a
        crowd, a wrong alignment finds several simultaneous pairs by chance; among a few people it finds none,
        so this asks more of a winner exactly where more people walk. Agreeing landmark maps are independent
        evidence and pass without it."""
        cfg = self.config
        if not cfg.relocalization_chance_test or self._maps_agree(best.transform):
            return True
        chance = ransac_concurrent(
            self.window.decorrelated_pairs(), cfg.relocalization_threshold, cfg.relocalization_iterations, self._rng
        )
        if chance is None or best.support >= cfg.relocalization_ratio * chance.support:
            return True
        logger.debug(
            "%s: winner (support %d) short of %g times the best chance fit (%d)",
            self._smoother.name,
            best.support,
            cfg.relocalization_ratio,
            chance.support,
        )
        return False

    def _distinct(self, best: Hypothesis, other: Hypothesis) -> bool:
        """Whether ``other`` is another alignment than ``best``, not the same one drifted: the median distance
        between ``T_best a`` and ``T_other a`` over the window's detections a of robot i (i's frame) exceeds
        twice ``relocalization_threshold`` [m]. Over a window in which the odometry drifts, the pairs of its
        older part fit a slightly moved copy of the newest alignment; that copy is no rival (a swap of two
        walkers moves them metres)."""
        return self._moved(best.transform, other.transform) > 2.0 * self.config.relocalization_threshold

    def _moved(self, first: gtsam.Pose2, second: gtsam.Pose2) -> float:
        """The median distance [m] between ``first a`` and ``second a`` over robot i's detections a of the
        window (i's frame); infinite without any."""
        points = self.window.pairs().a
        if not len(points):
            return math.inf
        moved = transform_points(first, points) - transform_points(second, points)
        return float(np.median(np.linalg.norm(moved, axis=1)))

    def _credible(self, best: Hypothesis, current_support: int, candidates) -> bool:
        """Whether ``best`` is a credible alternative to the current estimate over the window's ``candidates``.
        It must explain at least ``validation_min_support`` pairs and ``relocalization_ratio`` times the
        current support, and as many times the current estimate's simultaneous stamps (two or more pairs at
        once; at least that ratio), unless the landmark maps agree with it: one object's walk can be laid onto
        another's by many transforms, two objects at once or the cones tell them apart. The landmark maps,
        where there are any, must not agree less with it than with the estimate. Short of a candidate, it
        still contests the estimate: no registration under it and no validation by its own covariance, until
        a check finds the estimate supported or a search finds no such alternative."""
        cfg = self.config
        ratio = cfg.relocalization_ratio
        if best.support < max(cfg.validation_min_support, ratio * current_support):
            return False
        if not self._validated and not self._maps_agree(best.transform):
            # a validated estimate is guarded instead by the support that established it (_displaces_established)
            now = concurrent_support(candidates, self._smoother.transform, cfg.relocalization_threshold)
            if best.simultaneous < ratio * max(now.simultaneous if self._located else 0, 1):
                return False
        if self._located and self._landmarks.maps is not None:
            # the landmark maps must not disagree with the alternative
            return self._landmarks.agreement(best.transform) >= self._landmarks.agreement(self._smoother.transform)
        return True

    def _simultaneous_or_maps(self, hypothesis: Hypothesis, stamps: int | None = None) -> bool:
        """Whether ``hypothesis`` has ``stamps`` (default ``relocalization_min_simultaneous``) stamps with two
        pairs at once, or the landmark maps agree with it."""
        needed = self.config.relocalization_min_simultaneous if stamps is None else stamps
        enough = hypothesis.simultaneous >= needed
        return enough or self._maps_agree(hypothesis.transform)

    def _maps_agree(self, transform) -> bool:
        """Whether ``validation_map_pairs`` landmarks of the latest maps are mutual nearest neighbours within
        ``validation_map_distance`` under ``transform``: evidence independent of the detections, which stands in
        for the simultaneous pairs (two objects at once) when only one object is seen by both robots."""
        if self._landmarks.maps is None:
            return False
        agree = self._landmarks.agreement(transform, self.config.validation_map_distance)
        return agree >= self.config.validation_map_pairs

    def _confirm_candidate(self, current_support: int, candidates) -> Hypothesis | None:
        """The pending candidate, refined on the whole window, if the concurrent detections that arrived
        after it was found support it too (RANSAC picks the best of many hypotheses, so the data it chose
        from flatter a coincidental fit; data it has not seen do not); else None, and it is dropped."""
        if self._candidate is None:
            return None
        cfg = self.config
        candidate, since = self._candidate
        self._candidate = None
        threshold = cfg.relocalization_threshold
        fresh = self.window.pairs(after=since + 1e-9)
        fresh_support = concurrent_support(fresh, candidate.transform, threshold).support
        fresh_current = concurrent_support(fresh, self._smoother.transform, threshold).support if self._located else 0
        if fresh_support < cfg.relocalization_confirm_support or fresh_support < (
            cfg.relocalization_ratio * fresh_current
        ):
            logger.debug(
                "%s: relocalisation candidate (support %d) not confirmed by new data: %d pairs against %d",
                self._smoother.name,
                candidate.support,
                fresh_support,
                fresh_current,
            )
            return None
        whole = concurrent_support(candidates, candidate.transform, threshold)
        if whole.support < max(cfg.relocalization_min_support, cfg.relocalization_ratio * current_support):
            return None
        return refine_on_inliers(candidates, candidate.transform, threshold)
