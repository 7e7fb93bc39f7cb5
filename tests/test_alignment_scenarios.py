"""Scenario tests of the graph aligner's trust: short simulated logs of the benchmark's families where what the
aligner may rely on, and when, decides the outcome.

* ``static`` without landmarks and a wrong initial alignment (sigma_t = 1 m): the concurrent detections
  contest the prior before its own covariance, shrunk by pairs gated under it, could validate it; and two
  robots facing each other must not adopt the alignment that swaps two people walking side by side (180
  degrees off), which the first second supports about as well as the true one.
* ``unknown-start/no-landmarks``: a validated estimate that has lost sight of the people the two robots shared is
  not swapped for a chance fit of other people's walks (``relocalization_established_ratio``).
* ``unknown-start``: without an initial alignment nothing local moves the identity estimate (registered pairs,
  landmark ICP, map validation, the tracker's pairs) until the association-free search places it, and the
  tracker fuses nothing of a neighbour meanwhile.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from frontends.simulator import simulate
from frontends.simulator.families import draw_scenario
from motlee_graph.evaluation.groundtruth import true_alignment
from motlee_graph.io import read_log
from motlee_graph.replay import replay

CHI2_3_95 = 7.815


def _simulated(tmp_path, family: str, variant: str, seed: int, duration: float):
    drawn = draw_scenario(family, seed, variant, duration=duration)
    path = tmp_path / f"{family}-{variant}-{seed}.mcap"
    simulate(drawn.config, seed, path, validate=False)
    return path


def _replay_with_truth(path, on_pair, config=None):
    """Replay ``graph`` (with ``config``, defaults otherwise) and call ``on_pair(t, pair, aligner, estimate,
    error)`` for every ordered pair and frame (``t`` [s] since the first frame; ``error`` = Log(inv(T_est)
    T_true) [m, m, rad] before the frame's update, i.e. what the tracker used); returns the robots."""
    truth = {frame.stamp: frame for frame in read_log(path, groundtruth=True).frames}
    first = min(truth)
    kept = {}

    def on_frame(stamp, outputs, robots):
        kept.update(robots)
        frame = truth[stamp]
        for name, robot in robots.items():
            for neighbor, aligner in robot.aligners.items():
                estimate = aligner.estimate(stamp)
                true = true_alignment(frame.groundtruth_poses.poses, frame.odometry, name, neighbor)
                error = gtsam.Pose2.Logmap(estimate.transform.between(true))
                on_pair(stamp - first, (name, neighbor), aligner, estimate, error)

    replay(path, "graph", None, config, on_frame=on_frame)
    return kept


@pytest.mark.slow
def test_a_wrong_prior_is_contested_and_a_swapped_pair_of_walkers_not_adopted(tmp_path):
    """Seed 2 of static/sigma_t=1, 10 s: the priors are 0.6-3.3 m and up to 14 deg off. No pair couples its
    tracks through an estimate more than 1 m off (before the contest, ten of the twelve pairs coupled through
    their priors at the first check; before the runner-up test, r2 and r3 adopted the 180-degree swap, 19 m
    off, and kept it), and every pair ends within 0.15 m and 2 deg."""
    path = _simulated(tmp_path, "static", "sigma_t=1", 2, 10.0)
    coupled_far: list[tuple[float, tuple[str, str], float]] = []
    final: dict[tuple[str, str], np.ndarray] = {}

    def on_pair(t, pair, aligner, estimate, error):
        if estimate.coupled and np.linalg.norm(error[:2]) > 1.0:
            coupled_far.append((round(t, 1), pair, round(float(np.linalg.norm(error[:2])), 2)))
        final[pair] = error

    robots = _replay_with_truth(path, on_pair)
    assert not coupled_far, f"coupled through an estimate more than 1 m off: {coupled_far[:5]}"
    assert len(final) == 12
    for pair, error in final.items():
        assert np.linalg.norm(error[:2]) < 0.15 and abs(math.degrees(error[2])) < 2.0, (pair, error)
    assert sum(a.stats.relocalizations for r in robots.values() for a in r.aligners.values()) >= 6


@pytest.mark.slow
def test_without_an_initial_alignment_only_the_search_places_the_estimate(tmp_path):
    """Seed 2 of unknown-start/landmarks, 20 s (the robots first see a person together after 13-17 s): until a
        pair is located its estimate stays the identity with the unknown prior, the tracker couples nothing
        through it and its reported covariance covers its error; once located, it is within 0.5 m and 10 deg (the
    right mode: a wrong one is metres off). Before
        this, a lone registered pair moved the identity metres away within 2 s, and the cone maps then
        "validated" it."""
    path = _simulated(tmp_path, "unknown-start", "landmarks", 2, 20.0)
    unlocated_frames = located_frames = 0
    bad: list = []

    def on_pair(t, pair, aligner, estimate, error):
        nonlocal unlocated_frames, located_frames
        if not aligner.stats.relocalizations:  # without an initial alignment, located by a relocalisation only
            unlocated_frames += 1
            nees = float(error @ np.linalg.solve(estimate.covariance, error))
            if not estimate.transform.equals(gtsam.Pose2(), 1e-12) or estimate.coupled or nees > CHI2_3_95:
                bad.append((round(t, 1), pair, "unlocated", nees))
        elif t > 0:
            located_frames += 1
            if np.linalg.norm(error[:2]) > 0.5 or abs(math.degrees(error[2])) > 10.0:
                bad.append((round(t, 1), pair, "located", error))

    robots = _replay_with_truth(path, on_pair)
    assert not bad, bad[:5]
    aligners = [a for r in robots.values() for a in r.aligners.values()]
    assert all(a.trust.located == (a.stats.relocalizations > 0) for a in aligners)
    located = [a for a in aligners if a.trust.located]
    assert len(located) >= 4 and located_frames > 0 and unlocated_frames > 6 * 100
    for aligner in aligners:
        if not aligner.trust.located:  # nothing entered the smoother
            counts = aligner.stats
            assert counts.static_factors == counts.registered_factors == counts.dynamic_factors == 0


@pytest.mark.slow
def test_a_validated_estimate_that_lost_sight_is_not_swapped_for_a_chance_fit(tmp_path):
    """Seed 3 of unknown-start/no-landmarks, 40 s: every pair is placed at 22-23 s from 56-76 concurrent pairs;
    from about 30 s r2 and r1 see no person in common, and at 36 s the walks each sees fit the other's turned
    by 180 degrees (39 pairs, 11 stamps with two at once; the right estimate explains none of them). Without
    the established-support condition (``relocalization_established_ratio: 0``) r2->r1 adopts that fit, 9 m
    off, and couples through it; with the default it keeps its estimate, and no located pair couples through
    an estimate more than 0.5 m off."""
    path = _simulated(tmp_path, "unknown-start", "no-landmarks", 3, 40.0)

    def far_coupled(config):
        far: list[tuple[float, tuple[str, str], float]] = []

        def on_pair(t, pair, aligner, estimate, error):
            if estimate.coupled and np.linalg.norm(error[:2]) > 0.5:
                far.append((round(t, 1), pair, round(float(np.linalg.norm(error[:2])), 2)))

        robots = _replay_with_truth(path, on_pair, config)
        return far, robots

    off = {"alignment": {"graph": {"trust": {"relocalization_established_ratio": 0.0}}}}
    far, _ = far_coupled(off)
    assert any(pair == ("r2", "r1") and t > 30 for t, pair, _ in far), far[:5]  # the swap this test is about
    far, robots = far_coupled(None)
    assert not far, far[:5]
    aligners = [a for r in robots.values() for a in r.aligners.values()]
    assert all(a.trust.located for a in aligners)
    assert robots["r2"].aligners["r1"].stats.relocalizations == 1
