"""The per-robot Kalman-Consensus filter tracker (paper Sec. III), as a two-phase pipeline per frame.

Phase 1, :meth:`KCFTracker.begin_frame` (local, before talking to anyone):
    predict every track to the frame's stamp (after a gap, aged by the frames it skipped); transform this
    robot's detections into its local frame (head to tail); associate them with the tracks by global
    nearest neighbour, ranked by likelihood (``d^2 + ln det S``) inside a chi-square gate on the squared
    Mahalanobis distance d^2, in a cascade: tracks observed in the previous frame, then coasting tracks,
    then, for what is left, lost tracks (re-identification, by likelihood ratio and only where unambiguous;
    :mod:`.reidentification`; lost tracks move by a decaying velocity, :mod:`.motion`).
Then :meth:`KCFTracker.exchange_for` builds, for each neighbour j, the message ``(x^+, u, U, id)`` in j's
frame (tail to tail with the current estimate of T_i^j and Sigma_i^j). Sigma_i^j enters either as white
noise on each measurement (the paper's eqs. 2-3) or as a bias, one error common to all of them, that
receivers carry as a consider parameter (:mod:`motlee_graph.tracking.kcf`): then every association below
uses the track's whole covariance ``P + sum_j S_j S_j^T``.
Phase 2, :meth:`KCFTracker.fuse` (with every neighbour's message of this frame):
    map the neighbours' track ids to local tracks (remembered mappings, shared ids, else track-to-track
    association), adopt confirmed tracks that only neighbours see, sum everybody's information, apply the
    KCF update with the consensus term, and manage tracks.

Track management (distributed, after Casao et al., ICRA 2021): tentative tracks start at detections that
explain no track (:mod:`.initiation`); they are confirmed (by their likelihood-ratio score, :mod:`.scoring`),
coast, are lost (kept for re-identification, restarted on return with the velocity over the gap,
:mod:`.identity`), deleted and merged by :mod:`.management`; ids are team-wide (:mod:`.mapping`); a
neighbour's rows that the fusion leaves out may be *shown* for the frame as provisional tracks, never held
(:mod:`.reporting`). The frame's working state is :mod:`.frame`; the messages are built and read by
:mod:`.exchange`.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from itertools import repeat
from operator import attrgetter

import gtsam
import numpy as np

from ..config import TrackerConfig
from ..geometry import transform_points
from ..io.messages import Detection, Pose, Track
from ..transport.messages import TrackExchange
from ..types import DynamicCorrespondence
from .adaptation import ProcessNoiseScale
from .association import assign_gated, chi2_gate
from .bank import TrackBank, position_variance
from .exchange import CoObservations, Intake, NeighborSightings, alignment_policy, build_exchange, check_incoming
from .frame import FrameState
from .identity import remember_seen
from .initiation import TrackInitiator
from .kcf import consider_update, kcf_update
from .management import DuplicateMerger, FrameClock, change_rules, count_frame, frame_rules, lost_rows, skip_frames
from .mapping import TrackMapper
from .measurements import OwnDetections, information_form
from .motion import ConstantVelocity, DecayingVelocity, predict_tracks
from .reidentification import ReturnModel, account_for_newcomers, match_detections, resume_identities
from .reporting import provisional_tracks, reported_rows, reported_tracks
from .scoring import TrackScorer

__all__ = ["DynamicCorrespondence", "KCFTracker"]

_PROCESS_NOISE_SCALE_BOUNDS = (0.01, 10.0)  # s in Q = s Q(sigma_a): sigma_a within x0.1 and x3.2 of the config's


class KCFTracker:
    """Robot ``robot``'s distributed tracker of ``object_class`` objects.

    It composes ``sensing`` (:class:`OwnDetections`), ``bank`` (:class:`TrackBank`), ``mapper``
    (:class:`TrackMapper`), ``initiator`` (:class:`TrackInitiator`) and ``merger`` (:class:`DuplicateMerger`);
    ``predictor`` is injected (default :class:`ConstantVelocity` from the config).
    ``gate_scale`` (>= 1) widens the association gates; the paper's reactive tau_gate sets it.
    """

    def __init__(
        self,
        robot: str,
        config: TrackerConfig | None = None,
        *,
        object_class: str = "person",
        id_prefix: str | None = None,
        predictor: ConstantVelocity | None = None,
    ):
        self.robot = robot
        self.base_config = self.config = cfg = config or TrackerConfig()
        self.object_class = object_class
        self.predictor = predictor or ConstantVelocity(cfg.acceleration_noise)
        memory = cfg.process_noise_memory_frames
        self.process_noise = None if memory is None else ProcessNoiseScale(memory, *_PROCESS_NOISE_SCALE_BOUNDS)
        theta = cfg.lost_velocity_time
        self.lost_predictor = None if theta is None else DecayingVelocity(theta, cfg.lost_speed_sigma)
        self.scorer = TrackScorer(cfg)
        self.sensing = OwnDetections(object_class, cfg.own_pose_uncertainty, cfg.pose_uncertainty_horizon)
        self.bank = TrackBank()
        self.mapper = TrackMapper(cfg)
        self.initiator = TrackInitiator(id_prefix or robot, cfg)
        self.merger = DuplicateMerger(cfg)
        self.clock = FrameClock()
        self.gate_scale = 1.0
        self._frame = FrameState.before_first()
        self._frame_open = False
        self._received = NeighborSightings()
        self._co_observed = CoObservations()
        self._provisional: tuple[Track, ...] = ()
        self._coupled_before: dict[str, frozenset[str]] = {}  # per neighbour, the ids coupled in its last message

    # ------------------------------------------------------------------------------------------ state

    id_prefix = property(attrgetter("initiator.id_prefix"))
    stamp = property(attrgetter("_frame.stamp"), doc="The stamp of the current (or last) frame [s].")
    detections = property(
        attrgetter("_frame.detections.points"), doc="This frame's detections of the tracked class, local frame (M, 2)."
    )
    detection_noise = property(
        attrgetter("_frame.detections.noise"), doc="Their sensor-noise covariances in the local frame, (M, 2, 2)."
    )
    received = property(
        attrgetter("_received"), doc="What the last fusion's exchanges carried for frame alignment (NeighborSightings)."
    )
    correspondences = property(
        attrgetter("_co_observed.correspondences"),
        doc="""This frame's co-visible dynamic correspondences: tracks that this robot and a neighbour both
        measured (list of DynamicCorrespondence, built on first access).""",
    )

    @property
    def mappings(self) -> dict[tuple[str, str], str]:
        """``(sender, foreign id) -> local id`` (:class:`TrackMapper`); assign to replace them."""
        return self.mapper.links

    @mappings.setter
    def mappings(self, links: dict[tuple[str, str], str]) -> None:
        self.mapper.links = links

    def lost(self) -> np.ndarray:
        """Rows of tracks that are lost (established, unobserved for ``coast_frames`` frames)."""
        return lost_rows(self.bank, self.config.coast_frames)

    def _gate(self, probability: float) -> float:
        return chi2_gate(probability) * self.gate_scale

    def _require_frame(self, call: str) -> None:
        if not self._frame_open:
            raise RuntimeError(f"{self.robot}: {call} outside a frame; call begin_frame() first")

    # ------------------------------------------------------------------------------------------ phase 1

    def begin_frame(
        self,
        stamp: float,
        odometry_pose: gtsam.Pose2,
        odometry_covariance: np.ndarray,
        detections: Sequence[Detection],
    ) -> None:
        """Predict to ``stamp`` and associate this robot's ``detections`` (body frame) with its tracks."""
        previous = self._frame.stamp
        if self._frame_open:
            raise RuntimeError(f"{self.robot}: begin_frame({stamp}) called twice without fuse()")
        if previous is not None and stamp < previous:
            raise ValueError(f"{self.robot}: frame stamp {stamp} is older than the previous {previous}")
        self._frame_open = True
        self._co_observed = CoObservations()
        dt = 0.0 if previous is None else stamp - previous
        self._follow_detector()
        if missed := self.clock.missed(dt):  # a gap in the log: the frames it stands for age every track
            self.bank.keep(~skip_frames(self.bank, missed, self.config))
            self.mapper.keep_only(set(self.bank.ids))
        bank, lost = self.bank, self.lost()
        predict_tracks(bank, self.predictor, dt, lost, self.config.lost_diffusion, self.lost_predictor)
        own = self.sensing(stamp, odometry_pose, odometry_covariance, detections)
        self._frame = frame = FrameState(stamp, len(bank), own, bank.staleness.copy())
        self.scorer.sense(detections, self.object_class)
        cfg = self.config
        scorer = self.scorer if cfg.reidentify_by == "likelihood_ratio" else None
        gate, by_likelihood = self._gate(cfg.gate_probability), cfg.association_cost == "likelihood"
        pairs, frame.unassigned = match_detections(bank, own.points, own.covariances, lost, gate, by_likelihood, scorer)
        body = transform_points(odometry_pose.inverse(), bank.states[:, :2])  # the tracks' predicted positions
        self.scorer.count_association(bank, lost, pairs, len(own), body)
        for detection, track, stage in pairs:
            frame.record_own(track, detection)
            if stage == 2:
                self._reacquire(track, own.points[detection], own.covariances[detection])
        if self.process_noise is not None:
            self._adapt_process_noise(lost)

    def _follow_detector(self) -> None:
        """Scale the frame counts to the detector's estimated chance of reporting an object in view
        (:func:`~.management.frame_rules`); ``config`` is the config in effect, ``base_config`` the given one."""
        if self.base_config.frame_counts == "fixed":
            return
        rules = frame_rules(self.base_config, self.scorer.statistics.visible_detection_probability)
        old = self.config
        if (rules.coast_frames, rules.tentative_kappa) == (old.coast_frames, old.tentative_kappa):
            return  # the report limit changes with them (it is continuous; followed at the counts' steps)
        change_rules(self.bank, old, rules)
        self.config = self.mapper.config = self.merger.config = rules

    def _adapt_process_noise(self, lost: np.ndarray) -> None:
        """Take this frame's innovations on confirmed, live tracks into the process-noise scale, for the next
        prediction (:mod:`.adaptation`); S as in the association, the track's whole covariance."""
        bank, frame = self.bank, self._frame
        rows = np.flatnonzero(frame.own_observed & bank.confirmed & ~lost & ~frame.reinitialised)
        predicted = bank.covariances[rows, :2, :2]
        others = bank.total_covariances(rows)[:, :2, :2] - predicted  # the alignment-error terms
        innovations = frame.own_points[rows] - bank.states[rows, :2]
        self.process_noise.observe(innovations, frame.own_covariances[rows] + others, predicted)
        self.predictor.scale = self.process_noise.scale

    def _reacquire(self, row: int, point: np.ndarray, covariance: np.ndarray) -> None:
        """Restart lost ``row`` at a measurement, scored by its return's likelihood ratio (:mod:`.scoring`)."""
        score = self.scorer.return_score(self.bank, row, point, covariance)
        self.bank.scores[row] = self.bank.score_peaks[row] = score
        self.initiator.reacquire(self.bank, row, point, covariance, self._frame.stamp)
        self._frame.restarted(row)

    def exchange_for(
        self,
        neighbor: str,
        alignment: gtsam.Pose2,
        alignment_covariance: np.ndarray | None,
        odometry: Pose | None = None,
        *,
        coupled: bool = True,
        smoothed: bool = False,
    ) -> TrackExchange:
        """The KCF message for ``neighbor``: every track's prior and this frame's measurement, in j's frame.

        ``alignment_error`` "white" adds ``K Sigma_i^j K^T`` to each measurement's covariance (eqs. 2-3);
        "bias" sends the measurement without it and, in ``bias_loadings``, ``Lambda = K L`` with
        ``L L^T = Sigma_i^j``, so that the receiver carries the error as one shared bias. Which, and
        ``coupling_sigma``, this tracker's config says for an estimate that is ``smoothed`` or not
        (:func:`~motlee_graph.tracking.exchange.alignment_policy`).
        """
        self._require_frame("exchange_for()")
        coupling_sigma, alignment_error = alignment_policy(self.config, smoothed)
        held = None  # the band matters only where the rows are chosen by coupling_sigma
        if coupling_sigma is not None and alignment_covariance is not None and self.config.coupling_release != 1:
            before = self._coupled_before.get(neighbor, frozenset())
            held = np.array([track_id in before for track_id in self.bank.ids], dtype=bool)
        exchange = build_exchange(
            self.robot,
            neighbor,
            self.bank,
            self._frame,
            alignment,
            alignment_covariance,
            odometry,
            coupled=coupled,
            coupling_sigma=coupling_sigma,
            alignment_error=alignment_error,
            held=held,
            release=self.config.coupling_release,
        )
        rows = exchange.coupled
        self._coupled_before[neighbor] = frozenset(
            exchange.ids if rows is None else (i for i, c in zip(exchange.ids, rows.tolist(), strict=True) if c)
        )
        return exchange

    # ------------------------------------------------------------------------------------------ phase 2

    def fuse(self, exchanges: Sequence[TrackExchange], *, provisional_from: Collection[str] = ()) -> None:
        """Fuse the neighbours' messages of this frame and manage the tracks.

        ``provisional_from`` names the senders whose rows that this fusion leaves out (uncoupled, or unmeasured
        and unknown here) this robot may still report, unfused, as provisional tracks (see
        :meth:`provisional_tracks`).
        """
        self._require_frame("fuse()")
        check_incoming(self.robot, self._frame.stamp, exchanges)
        bank, frame = self.bank, self._frame
        frame.add_own_information()
        intake = Intake(exchanges, self.lost() & ~frame.reinitialised)
        for exchange in sorted(exchanges, key=lambda e: e.sender):
            self._take(exchange, intake)
        if intake.adopted and frame.unassigned:
            self._associate_leftovers(np.array(intake.adopted))
        self._received = intake.sightings()
        self.scorer.update(bank, frame, ~bank.confirmed & ~self.lost() & ~frame.reinitialised)
        self._update(intake)
        self._co_observed = intake.co_observations(bank, self._frame, self.config.correspondence_margin)
        self._manage()
        shown = self.reported()
        gate = self._gate(self.config.track_gate_probability)
        previous = {track.id for track in self._provisional}
        self._provisional = provisional_tracks(bank, shown, exchanges, provisional_from, intake.mapped, gate, previous)
        self._frame_open = False

    def _take(self, exchange: TrackExchange, intake: Intake) -> None:
        """Pair ``exchange``'s rows with local tracks and add what they carry to the frame's KCF sums: one pass
        over the pairs, in order, does what changes the bank (adoptions, re-acquisitions), then the sums of the
        other rows are added at once (:meth:`FrameState.add_rows`)."""
        bank, frame = self.bank, self._frame
        sender_lost = exchange.staleness >= self.config.coast_frames
        slot = bank.bias_slot(exchange.sender) if exchange.bias_loadings is not None else None
        pairs = self.mapper.map(exchange, bank, intake.lost_before, frame.reinitialised, self.gate_scale)
        if not pairs:
            return
        intake.take_rows(exchange, [foreign_row for foreign_row, _ in pairs])
        plain = self._plain_pairs(exchange, pairs, intake.lost_before, sender_lost)
        if plain is not None:
            self._add_pairs(exchange, intake, slot, *plain)
            return
        # The flags as lists, read once: the loop runs once per row and neighbour. What it changes (a row
        # re-acquired, rows adopted) is never read again in it, since a local row appears once in the pairs.
        lost, reinitialised = intake.lost_before.tolist(), frame.reinitialised.tolist()
        observed, sender_lost = exchange.observed.tolist(), sender_lost.tolist()
        foreign, local, mixed = [], [], []  # mixed: the rows that take the consensus term
        for foreign_row, local_row in pairs:
            if local_row is None:
                local_row, consensus = self._adopt(exchange, foreign_row, intake), False
            elif lost[local_row] and observed[foreign_row] and not reinitialised[local_row]:
                self._reacquired_by(exchange, foreign_row, local_row, slot)
                continue
            else:
                consensus = not (lost[local_row] or reinitialised[local_row] or sender_lost[foreign_row])
            foreign.append(foreign_row)
            local.append(local_row)
            mixed.append(consensus)
        if foreign:
            self._add_pairs(exchange, intake, slot, np.array(foreign), np.array(local), np.array(mixed))

    def _plain_pairs(self, exchange: TrackExchange, pairs, lost: np.ndarray, sender_lost: np.ndarray):
        """``(foreign, local, mixed)`` rows of ``pairs`` as :meth:`_take`'s loop makes them, at once, when none of
        them adopts or re-acquires a track (the usual frame); else None."""
        local = [local_row for _, local_row in pairs]
        if None in local:
            return None
        foreign, local = np.array([foreign_row for foreign_row, _ in pairs]), np.array(local)
        lost, reinitialised = lost[local], self._frame.reinitialised[local]
        if (lost & exchange.observed[foreign] & ~reinitialised).any():
            return None
        return foreign, local, ~(lost | reinitialised | sender_lost[foreign])

    def _add_pairs(
        self, exchange: TrackExchange, intake: Intake, slot: int | None, foreign, local, mixed: np.ndarray
    ) -> None:
        """Add the KCF sums of ``exchange``'s rows ``foreign`` to the ``local`` rows (the consensus term where
        ``mixed``) and note what the consider update and the correspondences need of them."""
        frame = self._frame
        rows, f = frame.add_rows(exchange, foreign, local, mixed, self.bank.states)
        intake.co_observed.extend(zip(rows.tolist(), f.tolist(), repeat(exchange)))
        if slot is not None:
            for local_row, foreign_row in zip(rows.tolist(), f.tolist(), strict=True):
                weighted = exchange.info_matrices[foreign_row] @ exchange.bias_loadings[foreign_row]
                intake.biased.append((local_row, slot, weighted))

    def _adopt(self, exchange: TrackExchange, row: int, intake: Intake) -> int:
        """Start a local copy of a neighbour's confirmed track, keeping its team-wide id."""
        local_row = self.initiator.adopt(self.bank, exchange, row, self._frame.stamp)
        self.mapper.link(exchange.sender, exchange.ids[row], exchange.ids[row])
        self._frame.grow(len(self.bank))
        intake.adopt(local_row)
        return local_row

    def _reacquired_by(self, exchange: TrackExchange, row: int, local_row: int, slot: int | None) -> None:
        """A neighbour re-acquired a track this robot has lost: restart it at that measurement."""
        info = exchange.info_matrices[row]
        self._reacquire(local_row, np.linalg.solve(info, exchange.info_vectors[row]), np.linalg.inv(info))
        if slot is not None:
            self.bank.bias_sensitivity[local_row, slot, :2] = exchange.bias_loadings[row]
        self._frame.observed[local_row] = True
        self._frame.neighbor_staleness[local_row] = 0

    def _associate_leftovers(self, adopted: np.ndarray) -> None:
        """Give this robot's unassigned detections a chance on the tracks adopted this frame."""
        bank, frame = self.bank, self._frame
        own = frame.detections
        rows = np.array(frame.unassigned)
        positions, covariances = bank.states[adopted, :2], bank.total_covariances(adopted)[:, :2, :2]
        pairs = assign_gated(
            own.points[rows], own.covariances[rows], positions, covariances, self._gate(self.config.gate_probability)
        )
        for m, a in pairs:
            detection, track = int(rows[m]), int(adopted[a])
            frame.record_own(track, detection)
            vector, matrix = information_form(own.points[detection][None], own.covariances[detection][None])
            frame.add_information(track, vector[0], matrix[0])
        taken = {int(rows[m]) for m, _ in pairs}
        frame.unassigned = [m for m in frame.unassigned if m not in taken]

    def _update(self, intake: Intake) -> None:
        """The KCF update of every track with the frame's sums, and the consider update of its sensitivities."""
        bank, frame = self.bank, self._frame
        consensus = frame.consensus if self.config.consensus else None
        bank.states, bank.covariances = kcf_update(
            bank.states, bank.covariances, frame.info_vectors, frame.info_matrices, consensus
        )
        if bank.bias_sensitivity.shape[1]:
            weighted = intake.weighted_loadings(bank.bias_sensitivity.shape[:2])
            bank.bias_sensitivity = consider_update(
                bank.bias_sensitivity, bank.covariances, frame.info_matrices, weighted
            )
        bank.updated_variance[frame.observed] = position_variance(bank.covariances[frame.observed])
        bank.existence[frame.observed] = 1.0
        remember_seen(bank, frame.observed, frame.stamp)

    def _manage(self) -> None:
        """Confirm, lose and delete; start tracks from the detections left over; merge duplicates."""
        bank, frame, cfg = self.bank, self._frame, self.config
        decided = self.scorer.decisions(bank) if cfg.confirmation == "score" else None
        unproven = ~bank.established
        keep = ~count_frame(bank, frame.observed, frame.neighbor_staleness, cfg, decided)
        born = np.flatnonzero(unproven & bank.established & keep)
        if cfg.reidentify_by == "likelihood_ratio":
            keep &= ~self._reidentify(born, keep)
        else:
            self.scorer.statistics.born(len(born))
        if not keep.all():
            bank.keep(keep)
            frame.keep(keep)
        bank.own_seen[: len(frame.own_observed)] = frame.own_observed
        if frame.unassigned:
            own, new = frame.detections, frame.unassigned
            self.initiator.start(bank, own.points[new], own.covariances[new], frame.stamp, self.scorer.start_score())
        for dropped, survivor in self.merger.merge(bank, frame.own_measured(len(bank))):
            self.mapper.rename(dropped, survivor)
        self.mapper.keep_only(set(bank.ids))

    def _reidentify(self, born: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """Deferred re-identification of the tracks ``born`` (confirmed this frame), then the lost tracks'
        accounting for those of them that took no lost id: returns the (n,) bool rows to delete, lost tracks
        replaced by a return or whose object is accounted for (:mod:`.reidentification`). Rows outside
        ``keep`` are deleted already."""
        bank, cfg, stats = self.bank, self.config, self.scorer.statistics
        lost = self.lost() & keep
        if not len(born) or not lost.any():
            stats.born(len(born))
            return np.zeros(len(bank), dtype=bool)
        model = ReturnModel(
            self._gate(cfg.gate_probability), stats.detection_probability, stats.birth_density, cfg.initial_speed_sigma
        )
        replaced, resumed = resume_identities(bank, self.mapper, born, np.flatnonzero(lost), model)
        newcomers = np.setdiff1d(born, resumed)
        stats.born(len(newcomers))  # the new targets: tracks confirmed that are no lost track's return
        lost &= ~replaced
        floor = cfg.lost_existence_floor
        if floor is None or not len(newcomers) or not lost.any():
            return replaced
        # the accounting weighs the alternative "a new target" with beta_NT counting this frame's newcomers
        account_for_newcomers(bank, newcomers, np.flatnonzero(lost), model._replace(birth_density=stats.birth_density))
        return replaced | (lost & (bank.existence < floor))

    # ------------------------------------------------------------------------------------------ output

    def reported(self) -> np.ndarray:
        """Rows this robot reports: confirmed, not lost, and (with ``report_max_coast_std``) not coasting for
        too long (:func:`~motlee_graph.tracking.reporting.reported_rows`)."""
        return reported_rows(self.bank, self.config)

    def confirmed_tracks(self) -> tuple[Track, ...]:
        """This robot's reported tracks (local frame), as the spec's Track entries, then this frame's
        provisional tracks (:meth:`provisional_tracks`)."""
        return reported_tracks(self.bank, self.reported()) + self._provisional

    def provisional_tracks(self) -> tuple[Track, ...]:
        """Neighbours' tracks reported this frame, unfused, for the senders in ``fuse``'s ``provisional_from``
        (:func:`.reporting.provisional_tracks`). Nothing of it outlasts the frame: once the alignment is trusted
        the same rows arrive coupled and are adopted under the same ids; if it is not, they stop being shown."""
        return self._provisional
