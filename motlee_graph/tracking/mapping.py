"""Track-to-track id mapping: which local track each row of a neighbour's :class:`TrackExchange` is.

A neighbour's rows arrive in this robot's local frame (states and covariances mapped with T_j^i, Sigma
included). Row r and local track t are compared by the squared Mahalanobis distance of their positions,
``d^2 = (p_r - p_t)^T (P_r + P_t)^-1 (p_r - p_t)`` with ``P_t`` the track's whole covariance without the
sender's own bias term (it is in ``P_r`` already), gated by the chi-square ``track_gate``; a neighbour's
measurement ``z = W^-1 w`` (covariance ``W^-1 + Lambda Lambda^T``) is compared with a track by the
``detection_gate``. The gates are chi-square quantiles (``track_gate_probability``, ``gate_probability``)
times the frame's ``gate_scale``. Pairings are one-to-one (GNN) within each step of :meth:`TrackMapper.map`.
"""

from __future__ import annotations

import numpy as np

from ..config import TrackerConfig
from ..transport.messages import TrackExchange
from .association import assign_gated, chi2_gate, solve_2x2_inverse
from .bank import TrackBank

__all__ = ["TrackMapper"]


class TrackMapper:
    """Remembers ``links[(sender, foreign id)] = local id`` across frames, and pairs each frame's rows.

    Ids converge across the team: when a foreign row is associated with a never-confirmed local track (any
    track, with ``id_convergence`` "always"), the local track takes the smaller of the two ids (both robots
    apply the same rule; a never-confirmed track has never been reported, so no id switch results).
    """

    def __init__(self, config: TrackerConfig):
        self.config = config
        self.links: dict[tuple[str, str], str] = {}

    def link(self, sender: str, foreign_id: str, local_id: str) -> None:
        self.links[(sender, foreign_id)] = local_id

    def rename(self, old: str, new: str) -> None:
        """Local track ``old`` is now ``new`` (renamed or merged into it)."""
        self.links = {k: (new if v == old else v) for k, v in self.links.items()}

    def keep_only(self, local_ids: set[str]) -> None:
        """Forget the links to local tracks that no longer exist."""
        if not local_ids.issuperset(self.links.values()):  # usually every link holds: no new dict then
            self.links = {key: local for key, local in self.links.items() if local in local_ids}

    def map(
        self,
        exchange: TrackExchange,
        bank: TrackBank,
        lost: np.ndarray,
        reinitialised: np.ndarray,
        gate_scale: float = 1.0,
    ) -> list[tuple[int, int | None]]:
        """Pair each foreign row with a local row; None means "adopt it"; rows left out are ignored.

        1. Rows whose remembered (or shared) id points to a live local track keep it while the two stay
           consistent (``track_gate``; a row the sender has lost, or a track re-acquired this frame, always is).
        2. Rows pointing to a track this robot has lost: if the neighbour measured it this frame and one of
           this robot's live tracks explains that measurement (``detection_gate``), the row is re-mapped there
           (both robots then follow the object, possibly under different ids, instead of reviving a
           duplicate); otherwise the identity link holds (and the lost track is re-acquired at the
           neighbour's measurement).
        3. Rows with no link are associated track-to-track with the free live tracks; confirmed rows the
           neighbour measured and nobody here explains are adopted.
        Rows the sender did not couple (its alignment too uncertain) are left out, and so are rows it has lost
        that no link holds.
        """
        track_gate = chi2_gate(self.config.track_gate_probability) * gate_scale
        detection_gate = chi2_gate(self.config.gate_probability) * gate_scale
        pairing = _Pairing(self, exchange, bank, lost)
        linked, to_lost, unknown = pairing.links()
        unknown += pairing.keep_consistent(linked, reinitialised, track_gate)
        pairing.follow_lost(to_lost, detection_gate)
        if unknown:
            pairing.associate(unknown, track_gate)
        return pairing.pairs


class _Pairing:
    """One exchange's pairing in progress: the local rows taken and the pairs found, in order."""

    def __init__(self, mapper: TrackMapper, exchange: TrackExchange, bank: TrackBank, lost: np.ndarray):
        self.mapper = mapper
        self.exchange = exchange
        self.bank = bank
        self.lost = lost
        self.sender_lost = exchange.staleness >= mapper.config.coast_frames
        self.index = bank.index()
        self.total = bank.total_covariances(exclude=exchange.sender)[:, :2, :2]
        self.used: set[int] = set()
        self.pairs: list[tuple[int, int | None]] = []

    def converge_id(self, local_row: int, foreign_id: str) -> None:
        """Rename the local track to the smaller of the two ids: a never-confirmed one, or any with
        ``id_convergence`` "always"."""
        bank = self.bank
        old = bank.ids[local_row]
        tentative_only = self.mapper.config.id_convergence == "tentative"
        if (tentative_only and bank.established[local_row]) or foreign_id >= old or foreign_id in self.index:
            return
        bank.ids[local_row] = foreign_id
        self.index[foreign_id] = self.index.pop(old)
        self.mapper.rename(old, foreign_id)

    def pair(self, row: int, local_row: int) -> None:
        self.used.add(local_row)
        self.mapper.link(self.exchange.sender, self.exchange.ids[row], self.bank.ids[local_row])
        self.pairs.append((row, local_row))

    def free(self) -> np.ndarray:
        """Live local rows not paired yet."""
        live = ~self.lost
        live[list(self.used)] = False
        return np.flatnonzero(live)

    def links(self) -> tuple[list[tuple[int, int]], list[tuple[int, int]], list[int]]:
        """The coupled rows by what their id points to: a live local row, a lost one, or none (not lost)."""
        exchange, coupled, index = self.exchange, self.exchange.coupled, self.index
        # per-row flags as lists: the loop runs once per row and neighbour, where numpy scalars cost most
        coupled = None if coupled is None else coupled.tolist()
        lost, sender_lost, link_of = self.lost.tolist(), self.sender_lost.tolist(), self.mapper.links.get
        # the local row of each id: its remembered link, else the id itself (shared ids), if either is a track
        local_rows = [index.get(link_of((exchange.sender, foreign_id), foreign_id)) for foreign_id in exchange.ids]
        linked: list[tuple[int, int]] = []
        to_lost: list[tuple[int, int]] = []
        unknown: list[int] = []
        for row, local_row in enumerate(local_rows):
            if coupled is not None and not coupled[row]:
                continue  # the sender's alignment is too uncertain to associate this row
            if local_row is None:
                if not sender_lost[row]:
                    unknown.append(row)
            elif lost[local_row]:
                to_lost.append((row, local_row))
            else:
                linked.append((row, local_row))
        return linked, to_lost, unknown

    def keep_consistent(self, linked: list[tuple[int, int]], reinitialised: np.ndarray, gate: float) -> list[int]:
        """Step 1; returns the rows whose link broke (or whose track was taken) and the sender has not lost."""
        if not linked:
            return []
        exchange, bank = self.exchange, self.bank
        rows, local_rows = (np.array(column) for column in zip(*linked, strict=True))
        delta = exchange.states[rows, :2] - bank.states[local_rows, :2]
        s_inv = solve_2x2_inverse(exchange.covariances[rows, :2, :2] + self.total[local_rows])
        consistent = np.einsum("ni,nij,nj->n", delta, s_inv, delta) <= gate
        consistent |= self.sender_lost[rows] | reinitialised[local_rows]
        broken: list[int] = []
        # self.pair inlined, and flags as lists: this loop runs once per linked row and neighbour
        sender, foreign_ids, local_ids = exchange.sender, exchange.ids, bank.ids
        links, used, sender_lost = self.mapper.links, self.used, self.sender_lost.tolist()
        for (row, local_row), ok in zip(linked, consistent.tolist(), strict=True):
            if ok and local_row not in used:
                used.add(local_row)
                links[(sender, foreign_ids[row])] = local_ids[local_row]
                self.pairs.append((row, local_row))
                continue
            if not ok:
                links.pop((sender, foreign_ids[row]), None)
            if not sender_lost[row]:
                broken.append(row)
        return broken

    def follow_lost(self, to_lost: list[tuple[int, int]], gate: float) -> None:
        """Step 2: re-map measured rows to the live tracks that explain them, else keep the identity link."""
        exchange = self.exchange
        measured = [(row, local_row) for row, local_row in to_lost if exchange.observed[row]]
        remapped: set[int] = set()
        free = self.free() if measured else np.zeros(0, dtype=int)
        if len(free):
            rows = np.array([row for row, _ in measured])
            covs = solve_2x2_inverse(exchange.info_matrices[rows])
            points = np.einsum("nij,nj->ni", covs, exchange.info_vectors[rows])
            if exchange.bias_loadings is not None:
                loadings = exchange.bias_loadings[rows]
                covs = covs + loadings @ loadings.swapaxes(1, 2)
            for m, f in assign_gated(points, covs, self.bank.states[free, :2], self.total[free], gate):
                self.pair(int(rows[m]), int(free[f]))
                remapped.add(int(rows[m]))
        for row, local_row in to_lost:
            if row not in remapped and local_row not in self.used:
                self.pair(row, local_row)

    def associate(self, unknown: list[int], gate: float) -> None:
        """Step 3: track-to-track association of the rows with no link, first with the free established tracks,
        then what is left with the tentative ones (a cascade: a tentative track beside an established one is
        usually a false alarm's, and one that took a neighbour's row would be confirmed by its support as a
        duplicate); (row, None) for those to adopt."""
        exchange, bank = self.exchange, self.bank
        free = self.free()
        matched: set[int] = set()
        established = bank.established[free]
        for candidates in (free[established], free[~established]):
            rows = np.array([row for row in unknown if row not in matched])
            if not len(candidates) or not len(rows):
                continue
            found = assign_gated(
                exchange.states[rows, :2],
                exchange.covariances[rows, :2, :2],
                bank.states[candidates, :2],
                self.total[candidates],
                gate,
            )
            for u, f in found:
                row, local_row = int(rows[u]), int(candidates[f])
                self.converge_id(local_row, exchange.ids[row])
                self.pair(row, local_row)
                matched.add(row)
        for row in unknown:
            if row in matched:
                continue
            if exchange.confirmed[row] and exchange.observed[row] and exchange.ids[row] not in self.index:
                self.pairs.append((row, None))
