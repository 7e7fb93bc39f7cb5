"""``trust``: whether the estimate of T_i^j may be relied on, and the relocalisation that replaces a wrong one.

Frames and units: T_i^j maps points from robot i's local frame into j's [m, rad]; stamps [s]; a period is
one smoother state. The state machine:

* **Validated**: confirmed by association-free evidence: at a check, the estimate explains
  ``validation_min_support`` pairs of the concurrent-detection window (mutual nearest neighbours within
  ``relocalization_threshold``); or ``validation_map_pairs`` landmarks of the two maps are mutual nearest
  neighbours within ``validation_map_distance``; or a relocalisation; or its translation uncertainty
  ``projected_sigma() <= validation_sigma`` (the largest standard deviation of where the estimate maps the
  pair's recent co-visible detections). Only then are correspondences from the tracker's
  own associations used: made under a loose prior they can be wrong and would pull the estimate along.
  Validation **lapses** when the estimate's uncertainty at the pair's recent co-visible detections grows past
  ``validation_lapse_sigma`` (a while without correspondences): then neither the tracker's pairs nor
  registered ones are used until association-free evidence validates it again.
* **Checks** (every ``relocalization_check_periods``): when the estimate explains fewer than
  ``relocalization_min_support`` pairs and ``relocalization_ratio`` times its support is below the pairs
  possible, RANSAC (:func:`~.relocalization.ransac_concurrent`) searches for an alignment far better
  supported (``>= max(min_support, ratio * support)``, ``relocalization_min_simultaneous`` stamps with two
  agreeing pairs, and not fewer landmark pairs than the estimate). The winner is a **candidate**: adopted at
  the next check only if the detections that arrived since support it too (``relocalization_confirm_support``
  pairs and ratio times the estimate's support on them); then the smoother restarts there with the prior
  ``relocalization_sigma_*``. Before the first check, the **startup search** runs on every frame whose window
  contradicts the prior.
* **Trusted** (the tracker couples its tracks through the estimate): no candidate waits, and validated or
  **uncontested** (``couple_before_validation``, a check has run). **Provisional** (the tracker may show the
  neighbour's unfused tracks): an ``initial_alignment``, at most one check so far, no candidate, and the
  startup search did not find the prior contradicted.
"""

from __future__ import annotations

import logging
import math
import zlib
from typing import TYPE_CHECKING

import numpy as np

from ..config import TrustConfig
from ..geometry import pose_jacobians, rotation
from .correspondences import LandmarkPairs
from .relocalization import ConcurrentWindow, Hypothesis, concurrent_support, ransac_concurrent, refine_on_inliers
from .smoother import AlignmentSmoother, pose_sigmas

if TYPE_CHECKING:
    from .graph import GraphStatistics

__all__ = ["AlignmentTrust"]

logger = logging.getLogger(__name__)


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
    ):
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
        associations. Without a waiting candidate, an uncertainty below ``validation_sigma`` (or relocalisation
        off) validates it; it lapses when the uncertainty has grown past ``validation_lapse_sigma``. Both are
        the largest standard deviation of where the estimate maps the pair's recent co-visible detections
        (:meth:`projected_sigma`)."""
        cfg = self.config
        if self._validated and cfg.validation_lapse_sigma is not None:
            if self.projected_sigma() > max(cfg.validation_lapse_sigma, self._validated_sigma):
                self._validated = False
                self._lapsed = True
                self._stats.lapses += 1
                logger.info("%s: validation lapsed (the estimate's uncertainty has grown)", self._smoother.name)
        if not self._validated and self._candidate is None:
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
        return self._candidate is None and (self.is_validated() or self._uncontested())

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
        """Whether unassociated co-visible detections may be paired under the estimate: validated (or
        ``register_before_validation``, unless a validation lapsed) and not contested by a waiting candidate."""
        validated = self.is_validated()
        before = self.config.register_before_validation and not self._lapsed
        return (validated or before) and self._candidate is None

    def _uncontested(self) -> bool:
        """Whether the tracker may already use the (unvalidated) prior: ``couple_before_validation`` is on,
        a relocalisation check has run, and no better-supported alignment is waiting for confirmation."""
        return self.config.couple_before_validation and self._last_check >= 1 and self._candidate is None

    def validate_with_maps(self) -> None:
        """Association-free evidence from the latest landmark maps: enough landmarks agree under the estimate."""
        if not self._validated:
            agree = self._landmarks.agreement(self._smoother.transform, self.config.validation_map_distance)
            self._validated = agree >= self.config.validation_map_pairs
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
        current_support = candidates.support(self._smoother.transform, cfg.relocalization_threshold)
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
        current_support = candidates.support(self._smoother.transform, cfg.relocalization_threshold)
        if current_support >= cfg.validation_min_support:
            self._validated = True  # association-free evidence confirms the current estimate
            self._regained()
        if self._beyond_improvement(current_support, possible):
            self._candidate = None  # the current estimate is supported, or nothing could be much better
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
        sigmas = pose_sigmas(cfg.relocalization_sigma_translation, cfg.relocalization_sigma_heading_deg)
        smoother.restart(k, t_k, best.transform, np.diag(sigmas**2))
        self._validated = True
        self._regained()
        self._stats.relocalizations += 1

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
        if (
            best is None
            or best.support < max(cfg.relocalization_min_support, cfg.relocalization_ratio * current_support)
            or best.simultaneous < cfg.relocalization_min_simultaneous
        ):
            return
        if self._landmarks.maps is not None:
            # the landmark maps, where there are any, must not disagree with the new alignment
            if self._landmarks.agreement(best.transform) < self._landmarks.agreement(self._smoother.transform):
                return
        self._candidate = (best, self.window.newest_stamp)  # confirmed on detections after the newest used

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
        fresh_current = concurrent_support(fresh, self._smoother.transform, threshold).support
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
