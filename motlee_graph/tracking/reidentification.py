"""Re-identification of lost tracks decided by likelihood ratio, and deferred where it is ambiguous.

A returning person may be any of the lost tracks near where they reappear, or somebody new. With P_D the
detection probability and beta_FA, beta_NT the false-alarm and new-target densities [1/m^2]
(:mod:`.scoring`), the hypotheses for a detection z that no live track explains have the weights

    l_t = P_D N(z; H x_t^+, S_t)  (lost track t returns),    l_0 = beta_FA + beta_NT  (clutter or new).

:func:`unambiguous_returns` keeps a re-acquisition of t only where t is the more likely explanation of all,
``l_t > sum_{t' != t} l_t' + l_0`` (posterior above 1/2). Otherwise the detection starts a new tentative
track and the decision waits: :func:`deferred_returns` takes it up when that track is confirmed, some frames
later, with its whole state, position and velocity (4 dof), against the lost tracks predicted to the same
time:

    l_t = P_D N(x - x_t; 0, P + P_t),    l_0 = beta_NT N(v; 0, sigma_s^2 I + P_vv),

a new target's velocity being a priori N(0, sigma_s^2 I), sigma_s = ``initial_speed_sigma``. The same
posterior test decides, and the confirmed track then carries the lost track's id.

A lost track whose object has come back under another id (the decision above went to "new") would otherwise
stay a candidate for every later return until it is deleted, kappa frames on: in a crowd most lost tracks
are such leftovers (25-33 per robot for 16 people, 14 of them tracked), and they make every return ambiguous.
So each lost track t carries e_t, the probability that its object is still unaccounted for, and every
hypothesis weight above is ``e_t l_t``. Each newcomer n (a track this robot confirmed this frame that is no
lost track's return) is t's object with posterior ``pi_nt = e_t l_nt / (sum_t' e_t' l_nt' + l_0)``, so

    e_t <- e_t prod_n (1 - pi_nt)

(:func:`account_for_newcomers`), and a lost track whose e_t falls below ``lost_existence_floor`` is
deleted. Tracks adopted from neighbours do not count as newcomers: under an uncertain alignment an adopted
row is often a duplicate of a track this robot has, and counting them cost 0.025 of team MOTA in the crowd
family with ``graph`` (docs/benchmark.md). Candidates come from the
gated pairs (k-d tree, :func:`~motlee_graph.tracking.gating.candidate_pairs`), so the cost stays
n log n in the frame's tracks and detections. Positions [m], velocities [m/s], local frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .association import assign_cascade
from .bank import TrackBank
from .gating import candidate_pairs
from .scoring import TrackScorer, log_likelihoods

__all__ = [
    "ReturnModel",
    "account_for_newcomers",
    "deferred_returns",
    "match_detections",
    "resume_identities",
    "return_posteriors",
    "unambiguous_returns",
]

_LOG_2PI = np.log(2.0 * np.pi)


class ReturnModel(NamedTuple):
    """What a deferred decision weighs a newcomer against the lost tracks with: the chi-square ``gate`` of the
    candidates' positions, the detection probability P_D, the new-target density beta_NT [1/m^2] and a new
    target's speed prior sigma_s [m/s] per axis."""

    gate: float
    detection_probability: float
    birth_density: float
    speed_sigma: float


def _posteriors(log_weights: np.ndarray, owners: np.ndarray, log_alternative: np.ndarray) -> np.ndarray:
    """For pairs (owner, candidate) with ``log_weights`` (n,), grouped by ``owners`` (n,), and per owner the log
    weight of the alternative (indexed by owner): each pair's posterior, its weight over the sum of its owner's
    pairs' and the alternative's. Shifted per owner by the largest log weight, so exp() neither under- nor
    overflows."""
    top = log_alternative.copy()
    np.maximum.at(top, owners, log_weights)
    weights = np.exp(log_weights - top[owners])
    totals = np.bincount(owners, weights=weights, minlength=len(log_alternative)) + np.exp(log_alternative - top)
    return weights / totals[owners]


def match_detections(
    bank: TrackBank,
    points: np.ndarray,
    covariances: np.ndarray,
    lost: np.ndarray,
    gate: float,
    by_likelihood: bool,
    scorer: TrackScorer | None,
) -> tuple[list[tuple[int, int, int]], list[int]]:
    """This robot's detections (M, 2) with covariances (M, 2, 2) against the bank's tracks, in a matching
    cascade (:func:`~motlee_graph.tracking.association.assign_cascade`): tracks observed last frame, then
    coasting ones, then the ``lost`` ones (re-identification). Squared Mahalanobis distances favour uncertain
    tracks, so in one joint assignment a coasting track could take the measurement of a well-tracked object
    next to it (ranking by likelihood, ``by_likelihood``, tempers it too). With a ``scorer``, a lost track is
    re-acquired only by likelihood ratio and unambiguously (module docstring). Returns ``(detection, row,
    stage)`` triples and the detections left."""
    live = ~lost
    fresh = live & (bank.staleness == 0)
    stages = [(np.flatnonzero(fresh), by_likelihood), (np.flatnonzero(live & ~fresh), by_likelihood)]
    lost_rows = np.flatnonzero(lost)
    stages.append((lost_rows, True, None if scorer is None else scorer.reidentify_bound()))
    total = bank.total_covariances()[:, :2, :2]
    pairs, unassigned = assign_cascade(points, covariances, bank.states[:, :2], total, stages, gate)
    returns = [(m, t) for m, t, stage in pairs if stage == 2]
    if scorer is None or not returns:
        return pairs, unassigned
    stats = scorer.statistics
    index = {int(row): i for i, row in enumerate(lost_rows)}
    keep = unambiguous_returns(
        points,
        covariances,
        bank.states[lost_rows, :2],
        total[lost_rows],
        [(m, index[t]) for m, t in returns],
        gate,
        stats.detection_probability,
        stats.clutter_density + stats.birth_density,
        bank.existence[lost_rows],
    )
    dropped = {m for (m, _), kept in zip(returns, keep, strict=True) if not kept}
    return [p for p in pairs if p[0] not in dropped], sorted([*unassigned, *dropped])


def unambiguous_returns(
    points: np.ndarray,
    covariances: np.ndarray,
    positions: np.ndarray,
    position_covariances: np.ndarray,
    pairs: list[tuple[int, int]],
    gate: float,
    detection_probability: float,
    alternative_density: float,
    existence: np.ndarray | None = None,
) -> list[bool]:
    """Whether each (detection, lost track) pair of ``pairs`` is unambiguous (module docstring): detections
    (M, 2) with covariances (M, 2, 2), the lost tracks' predicted positions (L, 2) and covariances (L, 2, 2),
    every lost track within the chi-square ``gate`` of the detection a competitor; ``alternative_density`` is
    beta_FA + beta_NT [1/m^2]; ``existence`` (L,) the lost tracks' e_t (default 1)."""
    if not pairs:
        return []
    rows, cols = candidate_pairs(points, covariances, positions, position_covariances, gate)
    log_p = np.log(detection_probability)
    chosen = np.array(pairs, dtype=np.int64)
    # the chosen pairs are in the gate by construction; add them in case rounding kept one out
    rows, cols = np.concatenate([rows, chosen[:, 0]]), np.concatenate([cols, chosen[:, 1]])
    key = np.unique(rows * (len(positions) + 1) + cols, return_index=True)[1]  # each pair once
    rows, cols = rows[key], cols[key]
    total = covariances[rows] + position_covariances[cols]
    innovation = points[rows] - positions[cols]
    log_w = log_p + log_likelihoods(innovation, total)
    if existence is not None:
        log_w = log_w + np.log(existence[cols])
    d2 = np.einsum("ni,nij,nj->n", innovation, np.linalg.inv(total), innovation)
    width = len(positions) + 1
    inside = (d2 <= gate) | np.isin(rows * width + cols, chosen[:, 0] * width + chosen[:, 1])
    rows, cols, log_w = rows[inside], cols[inside], log_w[inside]
    wins = _posteriors(log_w, rows, np.full(len(points), np.log(alternative_density))) > 0.5
    won = set(zip(rows[wins].tolist(), cols[wins].tolist(), strict=True))
    return [(int(m), int(t)) in won for m, t in pairs]


def return_posteriors(
    bank: TrackBank, newcomers: np.ndarray, lost: np.ndarray, model: ReturnModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(new rows, lost rows, pi)``: for every pair of a track of ``newcomers`` (rows) and a ``lost`` track (rows)
    within the chi-square ``model.gate`` of each other's positions, the posterior that the newcomer is the lost track's
    object, from their whole states and the lost track's e_t (module docstring); pairs outside the gate have
    posterior 0 and are not listed."""
    empty = np.zeros(0, dtype=np.int64)
    if not len(newcomers) or not len(lost):
        return empty, empty, np.zeros(0)
    covariances = bank.total_covariances()
    positions = bank.states[:, :2]
    rows, cols = candidate_pairs(
        positions[newcomers], covariances[newcomers, :2, :2], positions[lost], covariances[lost, :2, :2], model.gate
    )
    if not len(rows):
        return empty, empty, np.zeros(0)
    new, old = newcomers[rows], lost[cols]
    difference = bank.states[new] - bank.states[old]
    total = covariances[new] + covariances[old]
    d2 = np.einsum("ni,nij,nj->n", difference, np.linalg.inv(total), difference)
    log_w = np.log(model.detection_probability) - 0.5 * (d2 + np.linalg.slogdet(total)[1]) - 2.0 * _LOG_2PI
    log_w = log_w + np.log(bank.existence[old])
    velocity_covariance = covariances[newcomers, 2:, 2:] + np.eye(2) * model.speed_sigma**2
    log_new = np.log(model.birth_density) + log_likelihoods(bank.states[newcomers, 2:], velocity_covariance)
    return new, old, _posteriors(log_w, rows, log_new)


def deferred_returns(
    bank: TrackBank, confirmed: np.ndarray, lost: np.ndarray, model: ReturnModel
) -> list[tuple[int, int]]:
    """``(new row, lost row)``: the tracks ``confirmed`` this frame (rows, never established before) that are,
    unambiguously (posterior above 1/2), the return of a ``lost`` track (rows) (module docstring); each lost row
    at most once."""
    new, old, posterior = return_posteriors(bank, confirmed, lost, model)
    wins = posterior > 0.5
    out: list[tuple[int, int]] = []
    taken: set[int] = set()
    for r, c in sorted(zip(new[wins].tolist(), old[wins].tolist(), strict=True)):
        if c not in taken:
            out.append((r, c))
            taken.add(c)
    return out


def account_for_newcomers(bank: TrackBank, newcomers: np.ndarray, lost: np.ndarray, model: ReturnModel) -> None:
    """Lower the e_t of the ``lost`` tracks (rows) by the chance that one of the ``newcomers`` (rows: tracks
    confirmed this frame that are no lost track's return) is their object, ``e_t <- e_t prod_n (1 -
    pi_nt)`` (module docstring)."""
    _, old, posterior = return_posteriors(bank, newcomers, lost, model)
    if len(old):
        kept = np.ones(len(bank))
        np.multiply.at(kept, old, 1.0 - posterior)
        bank.existence *= kept


def resume_identities(
    bank: TrackBank, mapper, born: np.ndarray, lost: np.ndarray, model: ReturnModel
) -> tuple[np.ndarray, np.ndarray]:
    """Give the tracks ``born`` (rows confirmed this frame) that are unambiguously the return of a ``lost``
    track (rows) its id (:func:`deferred_returns`), renaming the links of ``mapper`` (a TrackMapper) to them;
    returns the (n,) bool lost rows they replace, to delete, and the rows of ``born`` that took an id."""
    replaced = np.zeros(len(bank), dtype=bool)
    resumed = []
    for new, old in deferred_returns(bank, born, lost, model):
        mapper.rename(bank.ids[new], bank.ids[old])
        bank.ids[new] = bank.ids[old]
        replaced[old] = True
        resumed.append(new)
    return replaced, np.array(resumed, dtype=np.int64)
