"""Comparison experiments: replay (log, method) jobs, score them, aggregate them and report.

* :mod:`.runner`: the jobs (:class:`RunSpec`, :class:`RunResult`), :func:`compare` (every method on every
  log), :func:`sweep` (a general list of jobs, grouped by label and method) and :func:`run_jobs` under both,
  serially or on an engine, with a progress bar.
* :mod:`.engines`: where the jobs run: :class:`LocalPool` (a process pool on this machine, the default) or
  :class:`DaskEngine` (a Dask distributed cluster); :func:`make_engine` picks one by name.
* :mod:`.statistics`: the headline numbers of a run (:class:`RunMetrics`), their mean and median per group
  (:func:`summarise`, :class:`GroupSummary`) and the log-by-log comparison with a reference
  (:func:`paired_differences`, :class:`PairedDifference`).
* :mod:`.report`: :class:`ComparisonResult`, the runs and aggregates of one comparison, and its text,
  Markdown and JSON reports; :data:`METRIC_LABELS`, the column headings.
* :mod:`.benchmark`: the matrix of ``motlee-graph benchmark`` on given logs (:func:`.benchmark.run_benchmark`,
  per-family means and paired differences against ``arun`` and ``groundtruth``, :func:`.benchmark.write_benchmark`);
  imported by name (``motlee_graph.experiments.benchmark``), not by this package.

:data:`METRIC_LABELS` and :class:`ComparisonResult` are imported from :mod:`.report` when first used (PEP
562): a worker process of the runner imports this package before it limits its threads, and :mod:`.report`
imports the evaluation (numpy), so importing the package must not import it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .engines import ENGINES, DaskEngine, Engine, EngineError, LocalPool, make_engine
from .runner import RunFailed, RunResult, RunSpec, compare, run_jobs, sweep
from .statistics import GroupSummary, PairedDifference, RunMetrics, paired_differences, summarise

if TYPE_CHECKING:
    from .report import METRIC_LABELS, ComparisonResult

__all__ = [
    "ENGINES",
    "METRIC_LABELS",
    "ComparisonResult",
    "DaskEngine",
    "Engine",
    "EngineError",
    "GroupSummary",
    "LocalPool",
    "PairedDifference",
    "RunFailed",
    "RunMetrics",
    "RunResult",
    "RunSpec",
    "compare",
    "make_engine",
    "paired_differences",
    "run_jobs",
    "summarise",
    "sweep",
]

_REPORT_NAMES = ("METRIC_LABELS", "ComparisonResult")


def __getattr__(name: str):
    if name in _REPORT_NAMES:
        from . import report

        return getattr(report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
