"""Every tunable of motlee_graph, as typed, documented, validated dataclasses loaded from YAML.

Load with :func:`load_config` (a YAML file, a mapping, or None for the defaults); write the resolved
config beside a run's outputs with :func:`motlee_graph.config.loader.dump_yaml`. Unknown keys and values of
the wrong type or range raise :class:`~motlee_graph.config.loader.ConfigError` naming the dotted key.

Units: metres, seconds, radians (except where a name says ``_deg``); probabilities in (0, 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from .loader import ConfigError, from_mapping, load_yaml, require

__all__ = [
    "AlignmentConfig",
    "ArunConfig",
    "Config",
    "ConfigError",
    "CorrespondenceConfig",
    "GraphConfig",
    "MappingConfig",
    "NodeConfig",
    "SmootherConfig",
    "TrackerConfig",
    "TrustConfig",
    "bundled_configs",
    "config_file",
    "load_config",
]


def _probability(value: float, key: str) -> None:
    require(0.0 < value < 1.0, key, f"must be a probability in (0, 1), got {value}")


@dataclass(frozen=True)
class TrackerConfig:
    """The Kalman-Consensus filter tracker (paper Sec. III)."""

    acceleration_noise: float = 1.0
    """sigma_a [m/s^2] of the constant-velocity model's white-noise acceleration (Q = sigma_a^2 * ...); with
    ``process_noise_memory_frames``, the start of the online estimate."""
    process_noise_memory_frames: float | None = 300.0
    """Estimate the process-noise level online, ``Q = s * Q(sigma_a)`` with s from this robot's innovations
    on its confirmed tracks by recursive maximum likelihood over about this many frames, within
    [0.01, 10] (:mod:`motlee_graph.tracking.adaptation`). null: s = 1."""
    initial_speed_sigma: float = 1.0
    """Standard deviation [m/s] of each velocity component of a new track."""
    gate_probability: float = 0.999
    """Local data association gate: admit a measurement-track pair when d^2 <= chi2.ppf(p, 2)."""
    association_cost: Literal["likelihood", "mahalanobis"] = "likelihood"
    """How the local association ranks the detection-track pairs inside the gate: "likelihood" by
    d^2 + ln det S (twice the negative log-likelihood of the innovation, up to a constant), "mahalanobis" by
    d^2 alone, which favours the more uncertain of two tracks. Re-identification of lost tracks always
    ranks by likelihood."""
    track_gate_probability: float = 0.999
    """Track-to-track association gate (positions, 2 dof) for mapping neighbours' track ids."""
    id_convergence: Literal["tentative", "always"] = "tentative"
    """Which local track takes the smaller id when it is first associated with a neighbour's track of another
    id, so that the robots name the object alike (each robot applies the same rule). "tentative": only a
    track never confirmed (it has never been reported, so no id switch results); "always": any track, at the
    cost of one id switch in this robot's output where the track had been reported under its own id (robots
    that saw an object before their alignment was trusted otherwise keep naming it differently)."""
    merge_distance: float = 0.3
    """Two local tracks closer than this [m] (and within the merge gate) are candidate duplicates."""
    merge_gate_probability: float = 0.9
    """...and their positions must be consistent at this chi-square level (2 dof) ..."""
    merge_frames: int = 10
    """...for this many consecutive frames, without both being measured by this robot in one frame."""
    confirm_hits: int = 3
    """With ``confirmation`` "hits": a tentative track is confirmed after this many frames in which some
    robot observed it."""
    confirmation: Literal["score", "hits"] = "hits"
    """How a tentative (or re-acquired) track is confirmed. "hits" (the default): after ``confirm_hits``
    observed frames. "score": by Wald's sequential test on its
    log-likelihood-ratio track score (target against false alarm; :mod:`motlee_graph.tracking.scoring`),
    ``L = ln(beta_NT / beta_FA) + sum_k ln(P_D N(z_k; H x_k^+, S_k) / beta_FA)``, ``+ ln(1 - P_D)`` per frame
    nobody observed it, confirmed at ``L >= ln((1 - beta) / alpha)`` and dropped once it has fallen
    ``ln((1 - alpha) / beta)`` below its running maximum (alpha ``score_false_confirm``, beta
    ``score_true_drop``); the clutter density beta_FA
    [1/m^2], the new-target density beta_NT and the detection probability P_D are estimated online from the
    robot's own association statistics. On the simulated families "score" gains (clutter: team MOTA 0.87
    against 0.75), but on MRCLAM dataset 6 it confirms nothing: while no track is confirmed, every detection
    counts as clutter and no birth is seen, so a new track starts below the drop bound (docs/benchmark.md)."""
    score_false_confirm: float = 1e-3
    """alpha of the track score's sequential test: the probability of confirming a track of false alarms."""
    score_true_drop: float = 0.01
    """beta of the track score's sequential test: the probability of dropping a true track before it is
    confirmed (a dropped re-acquisition goes back to being lost)."""
    score_memory_frames: float = 300.0
    """Memory [frames] of the online estimates of beta_FA, beta_NT and P_D (exponential forgetting)."""
    reidentify_by: Literal["likelihood_ratio", "gate"] = "likelihood_ratio"
    """When a detection may re-acquire a lost track. "likelihood_ratio": when its return is more likely than a
    false alarm or a new target, ``P_D N(z; H x^+, S) > beta_FA + beta_NT`` (estimated as for "score"), and
    inside the gate; "gate": whenever inside the gate."""
    lost_velocity_time: float | None = 3.0
    """theta [s]: a lost track keeps its velocity, which decays as an Ornstein-Uhlenbeck process of this
    time constant with the stationary standard deviation ``lost_speed_sigma`` per axis
    (:class:`motlee_graph.tracking.motion.DecayingVelocity`). None: the velocity is forgotten at loss and the
    position is a random walk of intensity ``lost_diffusion``."""
    lost_speed_sigma: float = 0.75
    """sigma_s [m/s]: the stationary standard deviation per axis of a lost person's velocity. With theta = 3 s
    the predicted position variance matches the squared errors of the prediction of the simulator's walkers
    (recorded ETH/UCY trajectories) 2 to 8 s ahead, in the mobile, clutter and crowd families alike."""
    lost_existence_floor: float | None = 0.1
    """A lost track is deleted once the probability that its object is still unaccounted for falls below this:
    each track this robot confirmed since the loss that is no lost track's return may be that object, with its
    posterior against every lost track in the gate and a new target
    (:func:`motlee_graph.tracking.reidentification.account_for_newcomers`; only with ``reidentify_by:
    likelihood_ratio``). None: lost tracks live until ``kappa``."""
    reacquire_velocity: Literal["gap", "zero"] = "gap"
    """The velocity a re-acquired lost track restarts with. "gap": observation-centric (OC-SORT), the mean
    velocity over the gap ``(z - p_seen) / (t - t_seen)`` from its last observed position p_seen [m] at
    t_seen [s], with covariance ``(R + P_seen) / tau^2 + sigma_a^2 tau / 3`` per axis (tau the gap [s], at
    most ``initial_speed_sigma^2``); "zero": zero velocity with ``initial_speed_sigma``."""
    coast_frames: int = 10
    """A confirmed track that no robot observed for this many frames is *lost*: it is no longer reported,
    its velocity is forgotten and its position uncertainty grows as a random walk (``lost_diffusion``),
    but it keeps its id for re-identification until it is deleted."""
    frame_counts: Literal["detector", "fixed"] = "fixed"
    """How ``coast_frames``, ``tentative_kappa`` and ``report_max_coast_std`` apply. "fixed" (the default): as
    given. "detector": as floors, scaled up for a detector that
    reports an object in view with a probability P_D below 0.5 per frame (estimated online, the
    fraction of confirmed live tracks inside the robot's sensing region that it measures), so that a track
    of an object still in view is lost as rarely as at P_D = 0.5: ``n ln(0.5) / ln(1 - P_D)`` frames
    (:func:`~motlee_graph.tracking.management.frame_rules`; MRCLAM's cameras, at P_D about 0.2, coast 3 times
    as long). Not the default: the estimate reads 0.5-0.6 in the ``clutter`` family, whose detector finds
    70-90 % of the people in view (tracks of false alarms and of people who left count as misses), and there
    the scaled counts cost 0.02 team MOTA with ``graph`` and 0.08 with ``groundtruth`` (docs/benchmark.md)."""
    lost_diffusion: float = 1.0
    """Position random-walk intensity [m^2/s] of a lost track (a pedestrian's wandering), when
    ``lost_velocity_time`` is None."""
    kappa: int = 300
    """Delete a track once established when no robot has observed it for kappa frames (Casao et al.)."""
    tentative_kappa: int = 3
    """Delete a tentative track (never confirmed) when no robot has observed it for this many frames."""
    consensus: bool = True
    """Apply the KCF consensus term M / (1 + ||M||) sum_j (x_j^+ - x_i^+)."""
    own_pose_uncertainty: Literal["full", "recent", "none"] = "recent"
    """What of the robot's own localisation uncertainty R~_i carries (head to tail, eq. 1):
    "full" is the paper's literal eq. 1 with the whole odometry covariance Sigma_i, which grows without
    bound although tracks live in the local frame, where only the drift over a track's recent history
    matters; "recent" adds the drift of the local frame over the last ``pose_uncertainty_horizon`` seconds
    (the growth of Sigma_i in the local frame over that time); "none" uses the sensor noise alone."""
    pose_uncertainty_horizon: float = 2.0
    """[s] The horizon of "recent"."""
    max_position_std: float = 3.0
    """Delete a track whose position standard deviation [m] exceeds this (it is lost)."""
    report_max_coast_std: float | None = 0.2
    """[m] Report a confirmed track only while the position variance it has gained since its last update with
    an observation (by anyone) is at most this squared: a track coasting on a stale velocity is kept for
    association but not claimed as an object. It is measured from the last update, not as an absolute
    sigma, so that a track observed only through an uncertain alignment is still reported. None: no limit."""
    alignment_error: Literal["auto", "white", "bias"] = "auto"
    """How a neighbour's measurements carry the error xi of T_i^j. "white": the paper's eqs. 2-3, K Sigma K^T
    added to every measurement's covariance, as if each frame's error were new. "bias": xi is one error
    shared by every measurement of this neighbour over time (it changes slowly, as a smoother's random walk
    says), so the tracker fuses with the rest of the noise and carries xi as a consider parameter; each track
    keeps its sensitivity to it and its covariance P + S S^T for association. White noise of the same size
    is averaged away frame after frame: the track then looks surer of its position than it is, and less sure
    of its velocity. "auto": "bias" for a smoothed estimate (``AlignmentEstimate.smoothed``: the graph
    back end), "white" otherwise (a realignment such as ``arun``, whose error jumps at each realignment)."""
    coupling_sigma: float | None = 1.0
    """[m] Couple a neighbour's track into the KCF only while the alignment's uncertainty projected at the
    track is below this (one standard deviation). Applies to smoothed estimates, whose covariance is a
    marginal; a realignment's covariance is a heuristic that says nothing to gate on. None: always couple.
    Where the covariance is consistent (the simulated families) coupling more gains (``drift`` 0.823 -> 0.875
    with None); where it is overconfident (MRCLAM, NEES 34-99 per window) coupled tracks through a wrong alignment are
    false positives (0.117 -> 0.046): docs/benchmark.md."""
    coupling_release: float = 1.5
    """A track coupled in the previous message stays coupled until its projected alignment error exceeds
    ``coupling_sigma`` times this (a hysteresis; 1: none). Without it, a track whose error hovers at the bound
    is coupled and dropped frame by frame, its copies at the neighbours coast and are withheld in turn, and
    identities flicker (``crowd`` seed 0 with the Cauchy loss: 2388 switches, 939 with the band)."""
    correspondence_margin: float | None = 3.0
    """A track both robots measured gives the frame alignment a co-visible correspondence only when its
    association is unambiguous under the sender's alignment error: ``margin * sigma <= d / 2``, sigma [m] the
    largest standard deviation of that error projected at the sender's measurement (its bias loading), d [m]
    the distance from either robot's measurement to its nearest other measurement in the frame
    (:func:`~motlee_graph.tracking.exchange.unambiguous`). Applies where the neighbour's error is carried as a
    bias; None: every co-visible track."""

    def __post_init__(self):
        require(self.acceleration_noise > 0, "acceleration_noise", "must be > 0")
        if self.process_noise_memory_frames is not None:
            require(self.process_noise_memory_frames >= 1, "process_noise_memory_frames", "must be >= 1 or null")
        require(self.initial_speed_sigma > 0, "initial_speed_sigma", "must be > 0")
        for key in ("gate_probability", "track_gate_probability", "merge_gate_probability"):
            _probability(getattr(self, key), key)
        require(self.merge_distance >= 0, "merge_distance", "must be >= 0")
        require(self.merge_frames >= 1, "merge_frames", "must be >= 1")
        require(self.confirm_hits >= 1, "confirm_hits", "must be >= 1")
        _probability(self.score_false_confirm, "score_false_confirm")
        _probability(self.score_true_drop, "score_true_drop")
        require(self.score_memory_frames >= 1, "score_memory_frames", "must be >= 1")
        require(
            self.lost_velocity_time is None or self.lost_velocity_time > 0, "lost_velocity_time", "must be > 0 or null"
        )
        floor = self.lost_existence_floor
        require(floor is None or 0 <= floor < 1, "lost_existence_floor", "must be in [0, 1) or null")
        require(self.lost_speed_sigma > 0, "lost_speed_sigma", "must be > 0")
        require(self.coast_frames >= 1, "coast_frames", "must be >= 1")
        require(self.lost_diffusion > 0, "lost_diffusion", "must be > 0")
        require(
            self.report_max_coast_std is None or self.report_max_coast_std > 0,
            "report_max_coast_std",
            "must be > 0 or null",
        )
        require(self.kappa >= self.coast_frames, "kappa", "must be >= coast_frames")
        require(self.tentative_kappa >= 1, "tentative_kappa", "must be >= 1")
        require(self.max_position_std > 0, "max_position_std", "must be > 0")
        require(self.pose_uncertainty_horizon > 0, "pose_uncertainty_horizon", "must be > 0")
        require(self.coupling_sigma is None or self.coupling_sigma > 0, "coupling_sigma", "must be > 0 or null")
        require(self.coupling_release >= 1, "coupling_release", "must be >= 1")
        require(
            self.correspondence_margin is None or self.correspondence_margin > 0,
            "correspondence_margin",
            "must be > 0 or null",
        )


@dataclass(frozen=True)
class MappingConfig:
    """The local landmark (cone) map used for frame alignment."""

    gate_probability: float = 0.99
    """Associate a cone detection with a map landmark when d^2 <= chi2.ppf(p, 2)."""
    max_association_distance: float = 1.0
    """...and the two are closer than this [m]."""
    confirm_hits: int = 3
    """A landmark is shared once it has been detected this many times."""
    drift_rate: float = 0.0
    """Extra random-walk variance [m^2/s] of a landmark's position in the local frame, on top of what the
    growth of the robot's odometry covariance implies (local frames drift against the world)."""
    forget_after: float = 60.0
    """Drop a landmark not seen for this long [s]."""
    share_period: float = 1.0
    """Share the map with neighbours every this many seconds (the paper: 1 Hz)."""

    def __post_init__(self):
        _probability(self.gate_probability, "gate_probability")
        require(self.max_association_distance > 0, "max_association_distance", "must be > 0")
        require(self.confirm_hits >= 1, "confirm_hits", "must be >= 1")
        require(self.drift_rate >= 0, "drift_rate", "must be >= 0")
        require(self.forget_after > 0, "forget_after", "must be > 0")
        require(self.share_period > 0, "share_period", "must be > 0")


@dataclass(frozen=True)
class ArunConfig:
    """The paper's realignment with weighted Arun's method (the baseline)."""

    source: Literal["auto", "static", "dynamic"] = "auto"
    """Correspondences: "auto" is the paper's rule (dynamic when eta >= tau_eta, else static landmarks)."""
    tau_eta: int = 100
    """The paper's tau_eta: use dynamic pairs when at least this many recent concurrent detections."""
    dynamic_window: int = 100
    """Keep this many recent dynamic pairs per neighbour (the authors' n_dets)."""
    dynamic_max_age: float = 10.0
    """...and only those from the last this many seconds [s]: eta counts *recent* concurrent detections."""
    min_landmark_pairs: int = 3
    """Static realignment needs at least this many mutual ICP correspondences."""
    icp_max_distance: float = 1.0
    """ICP correspondence distance [m]."""
    reactive_gate: bool = True
    """Scale the association gates with the size of T_realign (the paper's reactive tau_gate)."""
    gate_growth_rate: float = 2.5
    """Reactive gate: scale = max(1, rate * |T_realign| / unity_tolerance) (authors' defaults)."""
    gate_unity_tolerance: float = 1.0
    """|T_realign| [m-equivalent] at which the gate scale is ``gate_growth_rate``."""
    degrees_per_metre: float = 8.1712
    """|T| = |t| + |theta_deg| / degrees_per_metre (heading error equivalent to 1 m at ~7 m range)."""
    covariance_scale_translation: float = 1.0
    """Sigma_i^j heuristic: sigma_xy = scale * |delta t| + floor, with delta the latest realignment."""
    covariance_scale_heading: float = 1.0
    """...and sigma_theta = scale * |delta theta| + floor."""
    covariance_floor_translation: float = 0.05
    """[m]"""
    covariance_floor_heading_deg: float = 0.5
    """[deg]"""
    period: float = 1.0
    """Realign every this many seconds (the paper: 1 Hz, when maps arrive)."""

    def __post_init__(self):
        require(self.tau_eta >= 1, "tau_eta", "must be >= 1")
        require(self.dynamic_window >= 1, "dynamic_window", "must be >= 1")
        require(self.dynamic_max_age > 0, "dynamic_max_age", "must be > 0")
        require(self.min_landmark_pairs >= 2, "min_landmark_pairs", "must be >= 2 (Arun needs two points)")
        require(self.icp_max_distance > 0, "icp_max_distance", "must be > 0")
        require(self.gate_growth_rate > 0, "gate_growth_rate", "must be > 0")
        require(self.gate_unity_tolerance > 0, "gate_unity_tolerance", "must be > 0")
        require(self.degrees_per_metre > 0, "degrees_per_metre", "must be > 0")
        for key in ("covariance_scale_translation", "covariance_scale_heading"):
            require(getattr(self, key) >= 0, key, "must be >= 0")
        for key in ("covariance_floor_translation", "covariance_floor_heading_deg"):
            require(getattr(self, key) > 0, key, "must be > 0")
        require(self.period > 0, "period", "must be > 0")


@dataclass(frozen=True)
class SmootherConfig:
    """``alignment.graph.smoother``: the windowed fixed-lag smoother over the states X_k = T_i^j(t_k), its
    random walk, its priors and how correspondence factors enter it (:mod:`motlee_graph.alignment.smoother`)."""

    period: float = 1.0
    """One state T_i^j(t_k) per alignment period [s]."""
    lag: float = 30.0
    """Fixed-lag window [s] of the IncrementalFixedLagSmoother."""
    attach: Literal["observed", "newest"] = "observed"
    """Attach each correspondence to the state of the period it was observed in (with the drift since then
    added to its noise), or, as an ablation, to the newest state like a one-shot fit."""
    robust_loss: Literal["huber", "cauchy", "none"] = "cauchy"
    """The loss of every correspondence factor. Cauchy redescends: a pair far from what the others say weighs
    ever less, so a wrong landmark match that recurs share after share cannot pull the estimate along, as it
    does under Huber, whose influence never falls (``drift`` family 0.806 -> 0.870 team MOTA, NEES mean 6.5 ->
    2.4, with ``coupling_release``; docs/benchmark.md)."""
    robust_threshold: float = 2.0
    """Robust kernel threshold k on the whitened residual."""
    consistency_probability: float = 0.999
    """Reject a correspondence whose residual at the current estimate fails this chi-square test (2 dof),
    with its covariance plus the projected marginal Sigma_i^j. The sightings and the registered detection
    pairs are chosen inside the same gate."""
    random_walk_floor_translation: float = 0.002
    """Minimum random-walk standard deviation [m / sqrt(s)] of T_i^j, added to the odometry growth."""
    random_walk_floor_heading_deg: float = 0.02
    """[deg / sqrt(s)]"""
    random_walk_scale: float = 1.0
    """Multiplies the odometry-derived random-walk covariance."""
    prior_sigma_translation: float = 0.3
    """Prior on T_i^j(k0) from initial_alignment [m] (when the scenario gives one). The scenario does not
    say how good its initial alignment is; this must cover its error, or correct correspondences fail the
    consistency check at the start."""
    prior_sigma_heading_deg: float = 3.0
    unknown_prior_sigma_translation: float = 10.0
    """Prior [m] when initial_alignment is unknown (the estimate starts at identity). The reported Sigma_i^j
    also adds this (and the heading below) while the estimate is not trusted: before the first relocalisation
    check, unless validated, and while a relocalisation candidate waits. The tracker's covariance does not."""
    unknown_prior_sigma_heading_deg: float = 90.0

    def __post_init__(self):
        require(self.period > 0, "period", "must be > 0")
        require(self.lag >= 2 * self.period, "lag", "must be at least two periods")
        require(self.robust_threshold > 0, "robust_threshold", "must be > 0")
        _probability(self.consistency_probability, "consistency_probability")
        for key in (
            "random_walk_floor_translation",
            "random_walk_floor_heading_deg",
            "prior_sigma_translation",
            "prior_sigma_heading_deg",
            "unknown_prior_sigma_translation",
            "unknown_prior_sigma_heading_deg",
        ):
            require(getattr(self, key) > 0, key, "must be > 0")
        require(self.random_walk_scale > 0, "random_walk_scale", "must be > 0")


@dataclass(frozen=True)
class CorrespondenceConfig:
    """``alignment.graph.correspondences``: which point pairs X p_i = p_j the smoother gets, and how they are
    formed (:mod:`motlee_graph.alignment.correspondences`)."""

    use_static: bool = True
    """Use landmark (cone) correspondences."""
    use_dynamic: bool = True
    """Use co-visible dynamic-object correspondences (the tracker's pairs and the registered detections)."""
    use_sightings: Literal["auto", "on", "off"] = "auto"
    """Where robots track each other, pair a detection of the neighbour with its own odometry position
    ("auto": when the scenario's tracked class is ``robot``, as in the UTIAS MRCLAM logs)."""
    sighting_confidence: float | None = 0.99
    """A sighting pairs with the neighbour only if, among the team's robots this robot can place, the
    detection is the neighbour's with at least this posterior probability (Gaussian likelihoods at the
    predicted positions, equal priors); null: no such test."""
    max_landmark_gap: float = 5.0
    """Pair a landmark observation with a neighbour's observation of the same landmark at most this far
    apart in time [s]; the drift in the gap is added to the factor's noise."""
    icp_max_distance: float = 1.0
    """ICP correspondence distance [m] between the two landmark maps (seeded with the current estimate), or
    three standard deviations of the current alignment's uncertainty at the maps if that is larger ..."""
    icp_max_distance_limit: float = 1.0
    """... but never more than this [m]. The default keeps the radius fixed: a wide radius with a loose prior
    lets ICP lock onto wrong landmark pairs early on (measured on the mobile preset). A relocalisation
    candidate must not explain fewer landmark pairs within ``icp_max_distance`` than the current estimate."""
    dynamic_decimation: int = 1
    """Use every n-th co-visible dynamic pair of a track (consecutive frames are strongly correlated)."""
    landmark_covariance_floor: float = 0.0
    """Variance [m^2] added to each landmark observation (unmodelled cone-centre error)."""

    def __post_init__(self):
        if self.sighting_confidence is not None:
            require(0 < self.sighting_confidence < 1, "sighting_confidence", "must be in (0, 1) or null")
        require(self.max_landmark_gap >= 0, "max_landmark_gap", "must be >= 0")
        require(self.icp_max_distance > 0, "icp_max_distance", "must be > 0")
        require(
            self.icp_max_distance_limit >= self.icp_max_distance,
            "icp_max_distance_limit",
            "must be >= icp_max_distance",
        )
        require(self.dynamic_decimation >= 1, "dynamic_decimation", "must be >= 1")
        require(self.landmark_covariance_floor >= 0, "landmark_covariance_floor", "must be >= 0")


@dataclass(frozen=True)
class TrustConfig:
    """``alignment.graph.trust``: when the estimate is trusted: validation by association-free evidence, the
    relocalisation checks and candidates, and what the tracker may do meanwhile
    (:mod:`motlee_graph.alignment.trust`)."""

    relocalization: bool = True
    """Watch for gross misalignment: register all concurrent detections of the two robots without
    associations (RANSAC) and restart the smoother at a much better supported alignment."""
    relocalization_window: float = 8.0
    """[s] of concurrent detections the registration uses."""
    relocalization_threshold: float = 0.4
    """Inlier distance [m] of concurrent detection pairs."""
    relocalization_iterations: int = 200
    relocalization_check_periods: int = 1
    """Check the current estimate's support every this many periods."""
    relocalization_search_periods: int = 1
    """Search (RANSAC) at most once every this many periods while the current estimate lacks support."""
    relocalization_startup_search: bool = True
    """Before the first check, search on every frame that brings concurrent detections, once they are enough
    to contradict the prior: a wrong ``initial_alignment`` is then found as soon as the evidence allows and
    confirmed at the first check, one period earlier than a search at that check would allow."""
    relocalization_min_support: int = 15
    """A relocalisation happens when the current estimate explains fewer than this many concurrent pairs
    in the window, and another alignment explains at least this many..."""
    relocalization_ratio: float = 2.0
    """...and this many times the support of the current estimate, and this many times the support of its
    runner-up (the best alignment of the other pairs, when that one is as credible)..."""
    relocalization_chance_test: bool = True
    """A winner must also explain ``relocalization_ratio`` times the pairs of the best fit the same search
    finds on the window with the neighbour's detections shifted by half the window in time (where every fit is
    chance), unless the landmark maps agree with it: the bar rises with the crowd, estimated from the data."""
    relocalization_min_simultaneous: int = 3
    """...and at least this many stamps at which two or more pairs agree at once (two objects fix the
    transform; one object's straight walk can be laid onto another's by many transforms), unless
    ``validation_map_pairs`` landmarks of the two maps agree with it..."""
    relocalization_runner_up_simultaneous: int = 5
    """...where the runner-up counts only if it has this many such stamps (or agreeing maps), and moves the
    window's detections by more than twice ``relocalization_threshold`` from the winner. Measured on the
    benchmark's matrix: 3 and 5 place unknown-start pairs earlier than 5 and 5, and hold back no right
    candidate of the static and drift families that 3 and 3 held back (docs/results.md)."""
    relocalization_confirm_support: int = 5
    """...and a candidate found that way is adopted only at the next check, if the concurrent detections that
    arrived in between support it with at least this many pairs (and ``relocalization_ratio`` times the
    current estimate's support on them)."""
    relocalization_established_ratio: float = 1.0
    """A validated estimate is replaced by an alternative beyond its covariance (squared Mahalanobis distance
    of the jump above ``chi2.ppf(smoother.consistency_probability, 3)``) only if the alternative explains at
    least this many times the most concurrent pairs the estimate explained at a check since it was placed (or
    the support of the relocalisation that placed it); 0: no such condition. An estimate that explains no pair
    now has usually lost sight of what the robots shared, and chance fits of other people's walks come and go."""
    relocalization_sigma_translation: float = 0.3
    """Prior [m] on the state the smoother restarts from after a relocalisation."""
    relocalization_sigma_heading_deg: float = 3.0
    validation_min_support: int = 6
    """The estimate is validated once it explains this many concurrent detection pairs (association-free)."""
    validation_map_pairs: int = 3
    """... or once this many landmarks of the two maps are mutual nearest neighbours ..."""
    validation_map_distance: float = 0.3
    """... within this distance [m] under the current estimate ..."""
    validation_sigma: float = 0.25
    """[m] Co-visible pairs from the tracker's associations are used once the estimate has been confirmed by
    association-free evidence or its translation uncertainty is below this (see
    :mod:`motlee_graph.alignment.trust`)."""
    validation_lapse_sigma: float | None = 0.5
    """[m] A validated estimate whose uncertainty has grown (no correspondences for a while) so that the
    largest standard deviation of where it maps the pair's recent co-visible detections exceeds this is no
    longer validated: pairs formed by association under it would be guesses (several objects fit), so neither
    the tracker's pairs nor registered ones are used until association-free evidence validates it again.
    None: validation never lapses."""
    register_before_validation: bool = True
    """Use unambiguous co-visible detection pairs (gated under the prior) before the estimate is validated,
    unless it is doubted (a credible alternative contests it or another prior of the robot; see
    :mod:`motlee_graph.alignment.trust`). Never before an estimate without ``initial_alignment`` is located."""
    couple_before_validation: bool = True
    """Let the tracker use the prior (``initial_alignment`` with its covariance) before it is validated, once a
    relocalisation check has run, no better-supported alignment is waiting for confirmation and the prior is
    not doubted; tracker pairs still wait for validation. Off: nothing of the neighbour's is fused until the
    estimate is validated."""
    provisional_before_check: bool = True
    """With an ``initial_alignment``, until the second relocalisation check, while no candidate waits and the
    startup search has not found the prior contradicted, let the tracker report the neighbour's tracks that
    it does not fuse (all of them before the first check) as provisional tracks: shown where none of its own
    explain them, never fused or adopted, so that nothing of them outlasts a wrong prior. Until the second
    check because a track coupled at the first is adopted only once the neighbour measures it again."""

    def __post_init__(self):
        require(self.relocalization_window > 0, "relocalization_window", "must be > 0")
        require(self.relocalization_threshold > 0, "relocalization_threshold", "must be > 0")
        require(self.relocalization_iterations >= 1, "relocalization_iterations", "must be >= 1")
        require(self.relocalization_search_periods >= 1, "relocalization_search_periods", "must be >= 1")
        require(self.relocalization_check_periods >= 1, "relocalization_check_periods", "must be >= 1")
        require(self.relocalization_min_support >= 3, "relocalization_min_support", "must be >= 3")
        require(self.relocalization_ratio >= 1, "relocalization_ratio", "must be >= 1")
        require(self.relocalization_min_simultaneous >= 0, "relocalization_min_simultaneous", "must be >= 0")
        require(
            self.relocalization_runner_up_simultaneous >= 0, "relocalization_runner_up_simultaneous", "must be >= 0"
        )
        require(self.relocalization_confirm_support >= 0, "relocalization_confirm_support", "must be >= 0")
        require(self.relocalization_established_ratio >= 0, "relocalization_established_ratio", "must be >= 0")
        require(self.relocalization_sigma_translation > 0, "relocalization_sigma_translation", "must be > 0")
        require(self.relocalization_sigma_heading_deg > 0, "relocalization_sigma_heading_deg", "must be > 0")
        require(self.validation_sigma > 0, "validation_sigma", "must be > 0")
        require(
            self.validation_lapse_sigma is None or self.validation_lapse_sigma > self.validation_sigma,
            "validation_lapse_sigma",
            "must be None or above validation_sigma",
        )
        require(self.validation_min_support >= 1, "validation_min_support", "must be >= 1")
        require(self.validation_map_pairs >= 2, "validation_map_pairs", "must be >= 2")
        require(self.validation_map_distance > 0, "validation_map_distance", "must be > 0")


@dataclass(frozen=True)
class TeamConfig:
    """``alignment.graph.team``: the team's alignments estimated jointly from the estimates neighbours share
    (the reverse of j's T_j^i, and T_k^j T_i^k through every third robot k), fused by covariance
    intersection (:mod:`motlee_graph.alignment.team`)."""

    enabled: bool = True
    """Share this robot's smoothed estimates with its map shares and fuse the team's into its own."""
    consistency_probability: float = 0.999
    """Two estimates of one T_i^j agree when the squared Mahalanobis distance of their difference (3 dof,
    under the sum of their covariances) is within chi2.ppf(p, 3)."""
    min_agreeing: int = 2
    """A trusted estimate that disagrees with this many agreeing routes is taken for wrong: the pair takes
    their consensus and its smoother restarts there. An untrusted one is coupled through the team's
    consensus only with this many routes."""
    max_age: float = 3.0
    """Use a neighbour's shared estimate for at most this long [s] after its stamp (shares come every
    ``mapping.share_period``)."""

    def __post_init__(self):
        _probability(self.consistency_probability, "consistency_probability")
        require(self.min_agreeing >= 1, "min_agreeing", "must be >= 1")
        require(self.max_age > 0, "max_age", "must be > 0")


@dataclass(frozen=True)
class GraphConfig:
    """``alignment.graph``: our windowed GTSAM smoother over T_i^j(t) (:mod:`motlee_graph.alignment.graph`),
    one section per part of it."""

    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    correspondences: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)
    trust: TrustConfig = field(default_factory=TrustConfig)
    team: TeamConfig = field(default_factory=TeamConfig)
    feed_covariance: bool = True
    """Feed the marginal Sigma_i^j back into the tracker's tail-to-tail transforms (off: graph-nocov)."""


@dataclass(frozen=True)
class AlignmentConfig:
    """Frame alignment: settings of every method."""

    arun: ArunConfig = field(default_factory=ArunConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    output_period: float = 1.0
    """Write /<robot>/alignment/<neighbor> at least this often [s] (the spec: at least once a second)."""

    def __post_init__(self):
        require(0 < self.output_period <= 1.0, "output_period", "must be in (0, 1] s (the spec)")


@dataclass(frozen=True)
class NodeConfig:
    """The robot node."""

    frame_deadline: float = 0.5
    """Network transports: wait at most this long [s] for neighbours' messages of a frame."""
    stamp_window: float = 10.0
    """A neighbour's message stamped more than this [s of log time] before or after the node's current frame
    (or outside the log's span by as much) is rejected as bad: honest neighbours are within a few frames."""
    bad_message_limit: int = 3
    """After this many bad messages (values or stamps) from one neighbour, it is isolated."""
    isolation_period: float = 10.0
    """An isolated neighbour is ignored (and not waited for) for this long [s of log time]; then it is heard
    again with a clean slate, and isolated again after as many bad messages."""

    def __post_init__(self):
        require(self.frame_deadline > 0, "frame_deadline", "must be > 0")
        require(self.stamp_window > 0, "stamp_window", "must be > 0")
        require(self.bad_message_limit >= 1, "bad_message_limit", "must be >= 1")
        require(self.isolation_period >= 0, "isolation_period", "must be >= 0")


@dataclass(frozen=True)
class Config:
    """The whole configuration of a run."""

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    node: NodeConfig = field(default_factory=NodeConfig)


def bundled_configs() -> tuple[str, ...]:
    """Names of the configs shipped in ``motlee_graph/config/bundled/`` (``--config NAME`` takes them)."""
    folder = resources.files("motlee_graph.config").joinpath("bundled")
    return tuple(sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml")))


def config_file(source: str | Path) -> Path:
    """The YAML file behind ``--config``: an existing path, or the name of a bundled config (e.g. ``mrclam``).

    Raises:
        FileNotFoundError: neither a file nor a bundled name; the message lists the bundled names.
    """
    path = Path(source)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return path  # a path: load_yaml names it if it is missing
    if str(source) in bundled_configs():
        return Path(str(resources.files("motlee_graph.config").joinpath("bundled", f"{source}.yaml")))
    raise FileNotFoundError(
        f"config {str(source)!r}: no such file, and not a bundled config ({', '.join(bundled_configs())})"
    )


# Keys of earlier versions that now live elsewhere: named in the error instead of "unknown key".
MOVED_KEYS = {
    ("alignment", "graph", "coupling_sigma"): "tracker.coupling_sigma",
    ("alignment", "graph", "alignment_error"): "tracker.alignment_error",
    ("alignment", "arun", "alignment_error"): "tracker.alignment_error",
}


def _refuse_moved(data: Any) -> None:
    for keys, target in MOVED_KEYS.items():
        node = data
        for key in keys[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict) and keys[-1] in node:
            raise ConfigError(
                f"config key '{'.'.join(keys)}' moved to '{target}' in version 0.3 "
                "(the tracker's policy for every method's estimates)"
            )


def load_config(source: str | Path | dict[str, Any] | Config | None = None) -> Config:
    """The resolved :class:`Config` from a YAML path or bundled name, a mapping, a Config, or None (defaults)."""
    if source is None:
        return Config()
    if isinstance(source, Config):
        return source
    if isinstance(source, str | Path):
        path = config_file(source)
        data = load_yaml(path)
        try:
            _refuse_moved(data)
            return from_mapping(Config, data)
        except ConfigError as error:
            raise ConfigError(f"{path}: {error}") from None
    _refuse_moved(source)
    return from_mapping(Config, source)
