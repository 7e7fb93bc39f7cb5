"""The benchmark matrix: every method on every log of every scenario family, with per-family tables.

:func:`run_benchmark` replays ``methods`` on a set of :class:`BenchmarkLog` (a log and the family it belongs
to), through :func:`.runner.sweep` (the runs are grouped by family, the sweep's label), and returns a
:class:`BenchmarkResult`:

* per family and method, the mean over the family's logs of team MOTA, IDF1, ID switches, the median alignment
  error (translation [m], heading [deg]) and the NEES mean and fraction under the bound
  (:data:`TABLE_METRICS`);
* each method against each reference method (``arun`` and ``groundtruth``, where they were run), log by log
  within each family: the paired differences of :mod:`.statistics` (mean, standard error, 95 % t interval,
  logs above / below / equal, paired t-test) for :data:`PAIRED_METRICS`.

:func:`write_benchmark` writes the result beside the run outputs: ``benchmark.md`` (Markdown tables),
``benchmark.json`` (strict JSON, with every run's metrics and output file), ``benchmark.png`` (the per-family
means, :func:`motlee_graph.visualization.plots.plot_family_means`) and ``benchmark.config.yaml`` (the
resolved replay config, the benchmark's settings and every log with its parameters). Each file is written to a
temporary name first and renamed, and stale tables of an earlier run are removed before the runs start, so a
run that fails leaves no table that looks complete.

The logs can be anything in the log format with ground truth: :func:`logs_from_directory` takes every
``*.mcap`` under a folder, the family being the sub-folder (the layout the simulator's ``motlee-graph
benchmark`` writes its logs in). This module knows nothing of how the logs were made.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .runner import RunSpec, sweep
from .statistics import PairedDifference, RunMetrics

if TYPE_CHECKING:
    from .report import ComparisonResult

__all__ = [
    "DEFAULT_METHODS",
    "PAIRED_METRICS",
    "REFERENCES",
    "TABLE_METRICS",
    "BenchmarkFiles",
    "BenchmarkLog",
    "BenchmarkResult",
    "benchmark_files",
    "clear_outputs",
    "logs_from_directory",
    "run_benchmark",
    "write_benchmark",
]

DEFAULT_METHODS = ("graph", "arun", "groundtruth")
REFERENCES = ("arun", "groundtruth")
"""The methods every other method is compared with, log by log (those of them that were run)."""
TABLE_METRICS = (
    "mota",
    "idf1",
    "switches",
    "id_agreement",
    "translation_median",
    "heading_median_deg",
    "nees_mean",
    "nees_fraction_under_bound",
)
"""The :class:`~.statistics.RunMetrics` fields of the per-family table (means over the family's logs)."""
PAIRED_METRICS = ("mota", "idf1", "switches", "translation_median", "heading_median_deg")
"""The metrics compared log by log with each reference."""

_SEED = re.compile(r"seed-(\d+)")


@dataclass(frozen=True)
class BenchmarkLog:
    """One input of the matrix: ``log`` (a log with ground truth) in ``family`` (a label such as ``mobile``
    or ``static/sigma_t=1``), with its ``seed`` when it has one and numeric ``params`` (e.g. the values a
    scenario family drew), kept as sorted (name, value) pairs."""

    family: str
    log: str
    seed: int | None = None
    params: Any = ()

    def __post_init__(self):
        if not isinstance(self.family, str) or not self.family:
            raise ValueError(f"benchmark log {self.log}: the family must be a non-empty string, got {self.family!r}")
        object.__setattr__(self, "log", str(self.log))
        items = self.params.items() if isinstance(self.params, Mapping) else self.params
        params = tuple(sorted((str(k), float(v)) for k, v in items))
        for name, value in params:
            if not math.isfinite(value):
                raise ValueError(f"benchmark log {self.log}: parameter {name!r} is not finite ({value})")
        object.__setattr__(self, "params", params)


@dataclass(frozen=True)
class BenchmarkFiles:
    """Where :func:`write_benchmark` writes (all in one directory)."""

    markdown: Path
    json: Path
    plot: Path
    config: Path

    def all(self) -> tuple[Path, ...]:
        return (self.markdown, self.json, self.plot, self.config)


def benchmark_files(directory: str | Path) -> BenchmarkFiles:
    """The output files of a benchmark in ``directory``."""
    directory = Path(directory)
    names = ("benchmark.md", "benchmark.json", "benchmark.png", "benchmark.config.yaml")
    return BenchmarkFiles(*(directory / name for name in names))


def logs_from_directory(directory: str | Path) -> tuple[BenchmarkLog, ...]:
    """Every ``*.mcap`` under ``directory`` (recursively, sorted by path) as a :class:`BenchmarkLog`: the family
    is the folder relative to ``directory`` (``static/sigma_t=1`` for ``DIR/static/sigma_t=1/x.mcap``; the
    directory's own name for a log directly in it), the seed the number after ``seed-`` in the file name, if any.

    Raises:
        FileNotFoundError: ``directory`` is not a folder, or holds no ``*.mcap``.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"benchmark logs: no directory {directory}")
    logs = []
    for path in sorted(directory.rglob("*.mcap")):
        relative = path.parent.relative_to(directory).as_posix()
        family = directory.resolve().name if relative == "." else relative
        match = _SEED.search(path.stem)
        logs.append(BenchmarkLog(family, str(path), int(match.group(1)) if match else None))
    if not logs:
        raise FileNotFoundError(f"benchmark logs: no *.mcap file under {directory}")
    return tuple(logs)


@dataclass(frozen=True)
class BenchmarkResult:
    """The matrix's runs (``comparison``, grouped by family and method), the inputs and the paired differences
    against every reference that was run. ``wall_time`` [s] is the whole matrix's."""

    logs: tuple[BenchmarkLog, ...]
    methods: tuple[str, ...]
    comparison: ComparisonResult = field(repr=False)
    paired: tuple[PairedDifference, ...] = field(repr=False)
    wall_time: float = math.nan

    @property
    def families(self) -> tuple[str, ...]:
        """The families in the order their first log was given."""
        return tuple(dict.fromkeys(log.family for log in self.logs))

    @property
    def references(self) -> tuple[str, ...]:
        return tuple(r for r in REFERENCES if r in self.methods)

    def mean(self, family: str, method: str) -> RunMetrics:
        """The mean of every metric over ``family``'s logs, for ``method``."""
        return self.comparison.summary(method, family).mean

    def differences(self, family: str, method: str, reference: str, metric: str) -> PairedDifference:
        """``method`` against ``reference`` on ``family``'s logs for ``metric``."""
        for entry in self.paired:
            if (entry.label, entry.method, entry.reference, entry.metric) == (family, method, reference, metric):
                return entry
        raise KeyError(f"no paired difference of {method} against {reference} on {family} for {metric}")

    def to_dict(self) -> dict:
        """Strict JSON (non-finite numbers become None): the settings, the per-family means, the paired
        differences and every run (its family, seed, log, method, output file and metrics)."""
        from ..evaluation.alignment import NEES_BOUND
        from ..evaluation.results import jsonable

        seeds = {log.log: log.seed for log in self.logs}
        families = [
            {
                "family": summary.label,
                "method": summary.method,
                "logs": summary.runs,
                "mean": {name: getattr(summary.mean, name) for name in TABLE_METRICS},
            }
            for summary in self.comparison.summaries
        ]
        runs = [
            {
                "index": run.index,
                "family": run.label,
                "seed": seeds.get(run.log),
                "log": run.log,
                "method": run.method,
                "params": dict(run.spec.params),
                "output": run.output,
                "metrics": asdict(run.metrics),
            }
            for run in self.comparison.runs
        ]
        return jsonable(
            {
                "methods": list(self.methods),
                "references": list(self.references),
                "families": list(self.families),
                "table_metrics": list(TABLE_METRICS),
                "paired_metrics": list(PAIRED_METRICS),
                "nees_bound": NEES_BOUND,
                "jobs": self.comparison.jobs,
                "wall_time": self.wall_time,
                "family_means": families,
                "paired": [{"family": d.label, **_without_label(asdict(d))} for d in self.paired],
                "runs": runs,
            }
        )

    def to_markdown(self, title: str = "Benchmark") -> str:
        """The per-family means and, per reference, the paired differences, as Markdown tables."""
        from ..evaluation.alignment import NEES_BOUND
        from ..evaluation.tables import markdown_table
        from .report import METRIC_LABELS

        runs = len(self.comparison.runs)
        lines = [
            f"# {title}",
            "",
            f"{len(self.logs)} logs in {len(self.families)} families x {len(self.methods)} methods = {runs} runs "
            f"({self.comparison.jobs} jobs, {self.wall_time:.0f} s). Team MOTA and IDF1 are means over robots, IDSW "
            "sums over robots; alignment errors are the medians over every message of every pair (translation "
            f"[m], heading [deg]); NEES its mean and the fraction under {NEES_BOUND}. Every number is the mean over "
            "the family's logs.",
            "",
            "## Per family: means over the logs",
            "",
        ]
        header = ["family", "method", "logs", *(METRIC_LABELS[m] for m in TABLE_METRICS)]
        rows = [
            [s.label, s.method, str(s.runs), *(_cell(m, getattr(s.mean, m)) for m in TABLE_METRICS)]
            for s in self.comparison.summaries
        ]
        lines += markdown_table(header, rows, 2)
        for reference in self.references:
            lines += ["", f"## Against {reference}, log by log", ""]
            lines.append(
                f"Per log, the method's value minus {reference}'s on the same log; the mean over the family's logs "
                "and its 95 % t interval (none with one log). The last column counts the logs where MOTA is "
                "above / below / equal."
            )
            lines.append("")
            header = ["family", "method", "logs", *(METRIC_LABELS[m] for m in PAIRED_METRICS), "MOTA +/-/="]
            lines += markdown_table(header, self._paired_rows(reference), 2)
        return "\n".join(lines) + "\n"

    def _paired_rows(self, reference: str) -> list[list[str]]:
        rows = []
        for family in self.families:
            for method in self.methods:
                if method == reference:
                    continue
                try:
                    cells = [self.differences(family, method, reference, m) for m in PAIRED_METRICS]
                except KeyError:  # the method or the reference has no run in this family
                    continue
                mota = cells[0]
                counts = f"{mota.wins}/{mota.losses}/{mota.ties}"
                rows.append([family, method, str(len(mota.differences)), *(_interval(d) for d in cells), counts])
        return rows


def _without_label(values: dict) -> dict:
    values.pop("label")
    return values


def _cell(metric: str, value: float) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if metric == "switches":
        return f"{value:.1f}"
    if metric in ("heading_median_deg", "nees_mean"):
        return f"{value:.2f}"
    return f"{value:.3f}"


def _interval(difference: PairedDifference) -> str:
    """``+0.012 [-0.003, +0.027]``; the mean alone with one log, ``-`` with none."""
    if not math.isfinite(difference.mean):
        return "-"
    digits = 1 if difference.metric == "switches" else 2 if difference.metric == "heading_median_deg" else 3
    text = f"{difference.mean:+.{digits}f}"
    low, high = difference.interval
    if math.isfinite(low) and math.isfinite(high):
        text += f" [{low:+.{digits}f}, {high:+.{digits}f}]"
    return text


def run_benchmark(
    logs: Sequence[BenchmarkLog],
    methods: Sequence[str] = DEFAULT_METHODS,
    config=None,
    *,
    jobs: int | None = None,
    progress: bool = False,
    out_dir: str | Path | None = None,
    runner_options: Mapping[str, Any] | None = None,
) -> BenchmarkResult:
    """Replay every method on every log, score each run and compare the methods per family.

    Args:
        logs: the matrix's inputs, in the order the tables list them.
        methods: alignment methods (:data:`motlee_graph.replay.METHODS`); the references are those of
            :data:`REFERENCES` among them.
        config: the replay config of every run (YAML path, bundled name, mapping, Config or None).
        jobs, progress, out_dir: as for :func:`.runner.sweep` (``out_dir`` keeps every run's output).
        runner_options: further keyword arguments of :func:`.runner.sweep` (e.g. an execution engine), passed
            through unchanged.

    Raises:
        ValueError: no logs or methods, a log given twice, or a method given twice.
        RunFailed: a run failed (nothing is returned).
    """
    logs = list(logs)
    methods = list(methods)
    if not logs:
        raise ValueError("benchmark: no logs given")
    if not methods or len(set(methods)) != len(methods):
        raise ValueError(f"benchmark: methods must be given once each, got {methods}")
    seen: set[str] = set()
    for log in logs:
        if log.log in seen:
            raise ValueError(f"benchmark: log {log.log} is given twice")
        seen.add(log.log)
    specs = [
        RunSpec(log.family, log.log, method, config, (*log.params, *_seed_param(log)))
        for log in logs
        for method in methods
    ]
    start = time.perf_counter()
    comparison = sweep(specs, jobs=jobs, progress=progress, out_dir=out_dir, **dict(runner_options or {}))
    wall_time = time.perf_counter() - start
    paired: list[PairedDifference] = []
    for reference in (r for r in REFERENCES if r in methods):
        if len(methods) > 1:
            paired += comparison.paired(reference, PAIRED_METRICS)
    return BenchmarkResult(tuple(logs), tuple(methods), comparison, tuple(paired), wall_time)


def _seed_param(log: BenchmarkLog) -> tuple[tuple[str, float], ...]:
    return () if log.seed is None else (("seed", float(log.seed)),)


def clear_outputs(directory: str | Path) -> None:
    """Remove the tables, plot and config of an earlier benchmark in ``directory`` (before a new one runs, so
    that a failed run leaves none that look like its own)."""
    for path in benchmark_files(directory).all():
        path.unlink(missing_ok=True)


def _write_atomically(path: Path, text: str | None = None, writer=None) -> Path:
    """Write ``text`` (or call ``writer(temporary path)``) to a temporary file beside ``path``, then rename it."""
    partial = path.with_name(f".{path.name}.partial{path.suffix}")
    try:
        if writer is None:
            partial.write_text(text)
        else:
            writer(partial)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path


def write_benchmark(
    result: BenchmarkResult,
    directory: str | Path,
    *,
    config=None,
    settings: Mapping[str, Any] | None = None,
    title: str = "Benchmark",
) -> BenchmarkFiles:
    """Write ``result`` into ``directory`` (see the module docstring): the config file holds ``settings``
    (e.g. how the logs were made), the resolved replay ``config`` and every log with its seed and parameters.

    Raises:
        MissingExtra: matplotlib (the ``viz`` extra) is not installed; the tables are written before the plot.
    """
    import json

    from ..config import load_config
    from ..config.loader import to_mapping
    from ..visualization.plots import plot_family_means

    files = benchmark_files(directory)
    files.markdown.parent.mkdir(parents=True, exist_ok=True)
    described = {
        "benchmark": {"methods": list(result.methods), "families": list(result.families), **dict(settings or {})},
        "replay_config": to_mapping(load_config(config)),
        "logs": [{"family": g.family, "seed": g.seed, "log": g.log, "params": dict(g.params)} for g in result.logs],
    }
    import yaml

    _write_atomically(files.config, yaml.safe_dump(described, sort_keys=False, default_flow_style=None))
    _write_atomically(files.json, json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n")
    _write_atomically(files.markdown, result.to_markdown(title))
    _write_atomically(files.plot, writer=lambda path: plot_family_means(result.comparison, path, result.families))
    return files
