"""Statistics over scored runs: the headline numbers of a run, their aggregates and paired comparisons.

* :class:`RunMetrics`: the headline numbers of one run (team tracking, pooled alignment errors, wall time),
  taken from its :class:`~motlee_graph.evaluation.EvaluationResult`.
* :func:`summarise`: mean and median of each metric per group of runs (per method, or per (label, method)),
  a :class:`GroupSummary` each.
* :func:`paired_differences`: each method (or configuration label) against a reference, log by log (mean
  difference, its standard error and 95 % interval, wins and losses, paired t-test), a
  :class:`PairedDifference` each: scores vary far more from log to log than between methods, and pairing the
  runs of one log removes what the methods share.

Undefined values are NaN and are left out of every statistic. Worker processes of :mod:`.runner` import this
module before they limit their threads, so it imports nothing heavy at the top (scipy only when it is used).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .runner import RunResult

__all__ = ["GroupSummary", "PairedDifference", "RunMetrics", "paired_differences", "summarise"]


@dataclass(frozen=True)
class RunMetrics:
    """The headline numbers of one run (or their mean or median over runs, then every field is a float).

    Team tracking (means over robots; counts summed over robots): ``mota``, ``idf1``, ``motp`` [m],
    ``false_positives``, ``misses``, ``switches``; ``id_agreement``, the fraction of pairs of robots tracking an
    object in a frame whose tracks carry the same id; 10 s sliding-window MOTA ``window_mean_mota`` and
    ``window_min_mota``. Alignment, pooled over every message of every ordered pair: ``translation_median``,
    ``translation_p95`` [m], ``heading_median_deg``, ``heading_p95_deg`` [deg], ``nees_mean`` and
    ``nees_fraction_under_bound`` (NEES < 7.815), over ``alignment_messages`` messages. ``wall_time`` [s] is
    the replay's wall time (it is the only number that depends on the machine and on ``jobs``).
    """

    mota: float
    idf1: float
    motp: float
    false_positives: float
    misses: float
    switches: float
    id_agreement: float
    window_mean_mota: float
    window_min_mota: float
    translation_median: float
    translation_p95: float
    heading_median_deg: float
    heading_p95_deg: float
    nees_mean: float
    nees_fraction_under_bound: float
    alignment_messages: float
    wall_time: float

    @classmethod
    def from_evaluation(cls, evaluation, wall_time: float) -> RunMetrics:
        team, alignment = evaluation.team, evaluation.alignment
        return cls(
            mota=team.mota,
            idf1=team.idf1,
            motp=team.motp,
            false_positives=team.false_positives,
            misses=team.misses,
            switches=team.switches,
            id_agreement=team.id_agreement,
            window_mean_mota=team.window_mean,
            window_min_mota=team.window_min,
            translation_median=alignment.translation_median,
            translation_p95=alignment.translation_p95,
            heading_median_deg=alignment.heading_median_deg,
            heading_p95_deg=alignment.heading_p95_deg,
            nees_mean=alignment.nees_mean,
            nees_fraction_under_bound=alignment.nees_fraction_under_bound,
            alignment_messages=alignment.messages,
            wall_time=wall_time,
        )

    def without_wall_time(self) -> dict[str, float]:
        """The metrics as a dict, without the machine-dependent ``wall_time``."""
        values = asdict(self)
        values.pop("wall_time")
        return values


@dataclass(frozen=True)
class GroupSummary:
    """Runs of one group aggregated: ``mean`` and ``median`` of each metric over the runs where it is defined
    (NaN when it is defined in none). ``label`` is None when the grouping is by method only; ``params`` are
    the parameters all the group's runs share."""

    label: str | None
    method: str
    runs: int
    params: tuple[tuple[str, float], ...]
    mean: RunMetrics
    median: RunMetrics

    def param(self, name: str, default: float | None = None) -> float | None:
        return dict(self.params).get(name, default)


@dataclass(frozen=True)
class PairedDifference:
    """``metric(method) - metric(reference)`` on each log both were run on (within one ``label``), and its
    statistics over those logs.

    ``differences`` are per log, in run order (logs where either value is undefined are left out and
    counted in ``undefined``); ``mean`` is their mean, ``standard_error`` the sample standard deviation over
    sqrt(n), ``interval`` the two-sided 95 % Student-t interval of the mean, ``p_value`` the two-sided paired
    t-test's (``scipy.stats.ttest_rel``); the last three are NaN for fewer than two logs, and ``p_value``
    also when every difference is the same. ``wins``/``losses``/``ties`` count the logs where the
    difference is positive, negative or zero (for error-like metrics a positive difference is worse).
    """

    label: str | None
    method: str
    reference: str
    metric: str
    differences: tuple[float, ...]
    undefined: int
    mean: float
    standard_error: float
    interval: tuple[float, float]
    p_value: float
    wins: int
    losses: int
    ties: int


def _finite(values: Sequence[float]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def _aggregate(runs: Sequence[RunResult], statistic: Callable[[list[float]], float]) -> RunMetrics:
    values = {}
    for item in fields(RunMetrics):
        finite = _finite([getattr(r.metrics, item.name) for r in runs])
        values[item.name] = statistic(finite) if finite else float("nan")
    return RunMetrics(**values)


def _mean(values: list[float]) -> float:
    return math.fsum(values) / len(values)


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    middle = len(ordered) // 2
    return ordered[middle] if len(ordered) % 2 else 0.5 * (ordered[middle - 1] + ordered[middle])


def summarise(runs: Sequence[RunResult], group_by: Sequence[str] = ("method",)) -> tuple[GroupSummary, ...]:
    """Aggregate runs per group, in the order the groups first appear. ``group_by`` is ``("method",)`` or
    ``("label", "method")``."""
    if tuple(group_by) not in (("method",), ("label", "method")):
        raise ValueError(f"group_by must be ('method',) or ('label', 'method'), got {tuple(group_by)}")
    by_label = "label" in group_by
    groups: dict[tuple, list[RunResult]] = {}
    for run in runs:
        groups.setdefault((run.label if by_label else None, run.method), []).append(run)
    summaries = []
    for (label, method), members in groups.items():
        shared = set(members[0].spec.params)
        for member in members[1:]:
            shared &= set(member.spec.params)
        summaries.append(
            GroupSummary(
                label=label,
                method=method,
                runs=len(members),
                params=tuple(sorted(shared)),
                mean=_aggregate(members, _mean),
                median=_aggregate(members, _median),
            )
        )
    return tuple(summaries)


def paired_differences(
    runs: Sequence[RunResult],
    reference: str,
    metrics: Sequence[str] = ("mota",),
    group_by: Sequence[str] = ("method",),
    reference_kind: str = "method",
) -> tuple[PairedDifference, ...]:
    """Each group against ``reference``, log by log, for each of ``metrics`` (:class:`RunMetrics` fields):
    one :class:`PairedDifference` per group (``group_by`` as in :func:`summarise`) and metric, in the order
    they first appear in ``runs``.

    ``reference_kind`` "method": ``reference`` is a method, and a run is paired with that method's run of the
    same log and label (methods compared within each label). "label": ``reference`` is a label (e.g. the
    default configuration of an ablation), and a run of another label is paired with that label's run of the
    same log, whatever its method.

    Raises:
        ValueError: an unknown metric or kind, ``reference`` was not run, or a reference label has two runs
            on one log.
    """
    known = {item.name for item in fields(RunMetrics)}
    unknown = [m for m in metrics if m not in known]
    if unknown:
        raise ValueError(f"unknown metric(s) {', '.join(unknown)}; choose from {', '.join(sorted(known))}")
    if reference_kind not in ("method", "label"):
        raise ValueError(f"reference_kind must be 'method' or 'label', got {reference_kind!r}")
    groups = _paired_runs(runs, reference, reference_kind, by_label="label" in group_by)
    return tuple(
        _paired_difference(label, method, reference, metric, pairs)
        for (label, method), pairs in groups.items()
        for metric in metrics
    )


def _paired_runs(
    runs: Sequence[RunResult], reference: str, attribute: str, by_label: bool
) -> dict[tuple[str | None, str], list[tuple[RunResult, RunResult]]]:
    """(run, its reference run) pairs per group, in the order the groups first appear; ``attribute`` is the
    reference's kind, "method" (paired within the label and log) or "label" (paired within the log)."""
    if not any(getattr(r, attribute) == reference for r in runs):
        names = ", ".join(str(n) for n in dict.fromkeys(getattr(r, attribute) for r in runs))
        raise ValueError(f"reference {attribute} {reference!r} was not run ({attribute}s: {names})")

    def key(run: RunResult) -> tuple:
        return (run.label, run.log) if attribute == "method" else (run.log,)

    baseline: dict[tuple, RunResult] = {}
    for run in runs:
        if getattr(run, attribute) == reference:
            if key(run) in baseline:
                raise ValueError(f"reference label {reference!r} has two runs on {run.log}")
            baseline[key(run)] = run
    groups: dict[tuple[str | None, str], list[tuple[RunResult, RunResult]]] = {}
    for run in runs:
        if getattr(run, attribute) != reference and key(run) in baseline:
            groups.setdefault((run.label if by_label else None, run.method), []).append((run, baseline[key(run)]))
    return groups


def _paired_difference(
    label: str | None, method: str, reference: str, metric: str, runs: Sequence[tuple[RunResult, RunResult]]
) -> PairedDifference:
    """The statistics of ``metric`` over (run, reference run) pairs."""
    from scipy import stats  # here, not at the top: workers import this module before their thread limits

    pairs = [(getattr(run.metrics, metric), getattr(base.metrics, metric)) for run, base in runs]
    defined = [(float(a), float(b)) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
    differences = [a - b for a, b in defined]
    n = len(differences)
    mean = _mean(differences) if n else float("nan")
    standard_error = p_value = float("nan")
    interval = (float("nan"), float("nan"))
    if n >= 2:
        standard_error = statistics.stdev(differences) / math.sqrt(n)
        half = float(stats.t.ppf(0.975, n - 1)) * standard_error
        interval = (mean - half, mean + half)
        if standard_error > 0:
            values, references = zip(*defined, strict=True)
            p_value = float(stats.ttest_rel(values, references).pvalue)
    return PairedDifference(
        label=label,
        method=method,
        reference=reference,
        metric=metric,
        differences=tuple(differences),
        undefined=len(pairs) - n,
        mean=mean,
        standard_error=standard_error,
        interval=interval,
        p_value=p_value,
        wins=sum(d > 0 for d in differences),
        losses=sum(d < 0 for d in differences),
        ties=sum(d == 0 for d in differences),
    )
