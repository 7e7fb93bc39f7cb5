"""Reports of a comparison: :class:`ComparisonResult` (every run and the aggregates per group) as a text
report (:meth:`~ComparisonResult.format_table`, what ``motlee-graph compare`` prints), as Markdown
(:meth:`~ComparisonResult.to_markdown`) and as strict JSON (:meth:`~ComparisonResult.to_dict`), with the
column headings of the metrics (:data:`METRIC_LABELS`).

Units follow :mod:`motlee_graph.evaluation`: metres, seconds, degrees for heading errors; undefined values are
NaN in the results, ``-`` in the tables and ``None`` in the JSON. This module imports the evaluation (for
:data:`~motlee_graph.evaluation.NEES_BOUND` and the table formatter), so :mod:`.runner` imports it only when it
builds a result, never in a worker process.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..evaluation.alignment import NEES_BOUND
from ..evaluation.results import jsonable
from ..evaluation.tables import markdown_table, text_table
from .statistics import GroupSummary, PairedDifference, RunMetrics, paired_differences

if TYPE_CHECKING:
    from .runner import RunResult

__all__ = ["METRIC_LABELS", "ComparisonResult"]

METRIC_LABELS = {
    "mota": "MOTA",
    "idf1": "IDF1",
    "motp": "MOTP[m]",
    "false_positives": "FP",
    "misses": "FN",
    "switches": "IDSW",
    "id_agreement": "ID agree",
    "window_mean_mota": "win MOTA",
    "window_min_mota": "win min",
    "translation_median": "trans med[m]",
    "translation_p95": "trans p95[m]",
    "heading_median_deg": "head med[deg]",
    "heading_p95_deg": "head p95[deg]",
    "nees_mean": "NEES",
    "nees_fraction_under_bound": f"NEES<{NEES_BOUND}",
    "alignment_messages": "align msgs",
    "wall_time": "wall[s]",
}
"""Short column headings of the :class:`RunMetrics` fields, in order."""

_COUNT_FIELDS = ("false_positives", "misses", "switches", "alignment_messages")


@dataclass(frozen=True)
class ComparisonResult:
    """Every run (in job order) and the aggregates per group (per method, or per (label, method)); ``jobs``: the
    local pool's processes (None on a cluster, whose workers set it); ``engine``: where the runs ran (``"local"``,
    or e.g. ``"dask (tcp://10.0.0.1:8786)"``)."""

    runs: tuple[RunResult, ...]
    summaries: tuple[GroupSummary, ...]
    group_by: tuple[str, ...]
    jobs: int | None
    engine: str = "local"

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(r.method for r in self.runs))

    @property
    def logs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(r.log for r in self.runs))

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(r.label for r in self.runs))

    def run(self, log: str | Path, method: str, label: str | None = None) -> RunResult:
        """The run of ``method`` on ``log`` (and ``label``, when the jobs have several)."""
        for entry in self.runs:
            if entry.log == str(log) and entry.method == method and (label is None or entry.label == label):
                return entry
        raise KeyError(f"no run of {method!r} on {log}" + (f" with label {label!r}" if label else ""))

    def summary(self, method: str, label: str | None = None) -> GroupSummary:
        for entry in self.summaries:
            if entry.method == method and (label is None or entry.label == label):
                return entry
        raise KeyError(f"no summary for method {method!r}" + (f" and label {label!r}" if label else ""))

    def paired(
        self, reference: str, metrics: Sequence[str] = ("mota",), reference_kind: str = "method"
    ) -> tuple[PairedDifference, ...]:
        """:func:`paired_differences` of every other method (or label) against ``reference``."""
        return paired_differences(self.runs, reference, metrics, self.group_by, reference_kind)

    def to_dict(
        self,
        include_evaluation: bool = False,
        reference: str | None = None,
        paired_metrics: Sequence[str] = ("mota",),
        reference_kind: str = "method",
    ) -> dict:
        """Strict JSON (non-finite numbers become None). ``include_evaluation`` adds each run's full
        evaluation (without its series); ``reference`` adds the :meth:`paired` differences against it."""
        runs = []
        for entry in self.runs:
            item = {
                "index": entry.index,
                "label": entry.label,
                "log": entry.log,
                "method": entry.method,
                "params": dict(entry.spec.params),
                "output": entry.output,
                "frames": entry.replay.frames,
                "log_duration": entry.replay.log_duration,
                "metrics": asdict(entry.metrics),
            }
            if include_evaluation:
                item["evaluation"] = entry.evaluation.to_dict(include_series=False)
            runs.append(item)
        summaries = [
            {
                "label": s.label,
                "method": s.method,
                "runs": s.runs,
                "params": dict(s.params),
                "mean": asdict(s.mean),
                "median": asdict(s.median),
            }
            for s in self.summaries
        ]
        data = {
            "group_by": list(self.group_by),
            "jobs": self.jobs,
            "engine": self.engine,
            "methods": list(self.methods),
            "logs": list(self.logs),
            "nees_bound": NEES_BOUND,
            "summaries": summaries,
            "runs": runs,
        }
        if reference is not None:
            data["paired"] = [asdict(d) for d in self.paired(reference, paired_metrics, reference_kind)]
        return jsonable(data)

    def format_table(
        self, reference: str | None = None, paired_metrics: Sequence[str] = ("mota",), reference_kind: str = "method"
    ) -> str:
        """A readable text report: the aggregates (mean, and median over more than one run), with
        ``reference`` the paired differences against it (:meth:`paired`), then every run."""
        return _report(self, False, reference, paired_metrics, reference_kind)

    def to_markdown(
        self, reference: str | None = None, paired_metrics: Sequence[str] = ("mota",), reference_kind: str = "method"
    ) -> str:
        """The same report as :meth:`format_table`, as Markdown tables."""
        return _report(self, True, reference, paired_metrics, reference_kind)


def _cell(name: str, value: float, aggregate: bool) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if name in _COUNT_FIELDS:
        return f"{value:.1f}" if aggregate and value != round(value) else str(round(value))
    if name in ("heading_median_deg", "heading_p95_deg", "nees_mean", "wall_time"):
        return f"{value:.2f}"
    return f"{value:.3f}"


_TRACKING_COLUMNS = (
    "mota",
    "idf1",
    "motp",
    "false_positives",
    "misses",
    "switches",
    "id_agreement",
    "window_mean_mota",
    "window_min_mota",
    "wall_time",
)
_ALIGNMENT_COLUMNS = (
    "alignment_messages",
    "translation_median",
    "translation_p95",
    "heading_median_deg",
    "heading_p95_deg",
    "nees_mean",
    "nees_fraction_under_bound",
)


def _metric_cells(metrics: RunMetrics, columns: Sequence[str], aggregate: bool) -> list[str]:
    return [_cell(name, getattr(metrics, name), aggregate) for name in columns]


def _group_name(summary: GroupSummary) -> list[str]:
    return [summary.method] if summary.label is None else [summary.label, summary.method]


def _signed(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:+.4f}"


_SECTIONS = (("Tracking", _TRACKING_COLUMNS), ("Alignment", _ALIGNMENT_COLUMNS))


class _Lines:
    """The lines of a report, as text or as Markdown (a title, ``##`` headings, Markdown tables)."""

    def __init__(self, markdown: bool):
        self.markdown = markdown
        self.lines: list[str] = ["# Comparison", ""] if markdown else []

    def heading(self, text: str) -> None:
        self.lines += ["", f"## {text}", ""] if self.markdown else ["", text]

    def table(self, header: list[str], rows: list[list[str]], keys: int) -> None:
        self.lines += (markdown_table if self.markdown else text_table)(header, rows, keys)


def _report(
    result: ComparisonResult,
    markdown: bool,
    reference: str | None = None,
    paired_metrics: Sequence[str] = ("mota",),
    reference_kind: str = "method",
) -> str:
    out = _Lines(markdown)
    where = f"{result.jobs} job(s)" if result.jobs is not None else f"on {result.engine}"
    out.lines.append(
        f"{len(result.runs)} runs: {len(result.logs)} log(s) x {len(result.methods)} method(s), {where}. "
        "Team MOTA, IDF1, MOTP [m] and window MOTA are means over robots, FP/FN/IDSW sums over robots; alignment "
        f"errors are pooled over every message of every pair (translation [m], heading [deg], NEES bound {NEES_BOUND})."
    )
    _aggregate_tables(out, result)
    if reference is not None:
        _paired_table(out, result, reference, result.paired(reference, paired_metrics, reference_kind))
    _run_tables(out, result)
    return "\n".join(out.lines) + "\n"


def _aggregate_tables(out: _Lines, result: ComparisonResult) -> None:
    """Per group: the mean of each metric over the runs, and the median too when a group has several."""
    key_header = ["label", "method"] if "label" in result.group_by else ["method"]
    many = any(s.runs > 1 for s in result.summaries)
    for statistic in ("mean", "median") if many else ("mean",):
        for title, columns in _SECTIONS:
            out.heading(f"{title}: {statistic} over runs, per {' and '.join(result.group_by)}")
            header = [*key_header, "runs", *(METRIC_LABELS[c] for c in columns)]
            rows = [
                [*_group_name(s), str(s.runs), *_metric_cells(getattr(s, statistic), columns, aggregate=True)]
                for s in result.summaries
            ]
            out.table(header, rows, len(key_header))


def _paired_table(
    out: _Lines, result: ComparisonResult, reference: str, differences: Sequence[PairedDifference]
) -> None:
    by_label = "label" in result.group_by
    key_header = ["label", "method"] if by_label else ["method"]
    out.heading(f"Paired differences against {reference}, log by log")
    out.lines.append(
        f"Per log, the value minus {reference}'s; mean, its standard error, 95 % t interval, "
        "logs where it is above / below / equal, and the paired t-test's two-sided p."
    )
    if out.markdown:
        out.lines.append("")
    header = [*key_header, "metric", "logs", "mean diff", "std err", "95 % interval", "above/below/equal", "p"]
    rows = [
        [
            *([d.label, d.method] if by_label else [d.method]),
            METRIC_LABELS[d.metric],
            str(len(d.differences)),
            _signed(d.mean),
            "-" if math.isnan(d.standard_error) else f"{d.standard_error:.4f}",
            "-" if math.isnan(d.interval[0]) else f"[{_signed(d.interval[0])}, {_signed(d.interval[1])}]",
            f"{d.wins}/{d.losses}/{d.ties}",
            "-" if math.isnan(d.p_value) else f"{d.p_value:.2f}",
        ]
        for d in differences
    ]
    out.table(header, rows, len(key_header))


def _run_tables(out: _Lines, result: ComparisonResult) -> None:
    """Every run's metrics, in job order."""
    by_label = "label" in result.group_by
    run_keys = ["label", "log", "method"] if by_label else ["log", "method"]
    for title, columns in _SECTIONS:
        out.heading(f"{title}: per run")
        rows = []
        for run in result.runs:
            keys = [run.label] if by_label else []
            rows.append([*keys, Path(run.log).name, run.method, *_metric_cells(run.metrics, columns, aggregate=False)])
        out.table([*run_keys, *(METRIC_LABELS[c] for c in columns)], rows, len(run_keys))
