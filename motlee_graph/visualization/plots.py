"""Small PNG plots of evaluation and comparison results (matplotlib, Agg canvas, no pyplot state).

Every function takes result objects and a path, writes a PNG there and returns the path:

* parameter sweeps (a :class:`~motlee_graph.experiments.ComparisonResult` of
  :func:`~motlee_graph.experiments.sweep`, or its runs): :func:`plot_mota_vs_parameter` (MOTA vs sigma_t, with
  reference lines at 0.5 and 0) and :func:`plot_counts_vs_parameter` (FP, FN, IDSW vs sigma_t); the x value
  of a run is its ``RunSpec.params[parameter]``, or its label read as a number;
* time series per method (a ComparisonResult, runs, one :class:`~motlee_graph.evaluation.EvaluationResult`,
  a sequence of them, or a mapping name -> EvaluationResult): :func:`plot_window_mota` (team 10 s sliding
  MOTA), :func:`plot_alignment_errors` (heading and translation error over time),
  :func:`plot_alignment_histogram`, :func:`plot_nees` (NEES with the chi-square 95 % bounds);
* families (:func:`plot_family_means`): per label (e.g. a scenario family of ``motlee-graph benchmark``) and
  method, the mean of a few metrics over the runs, with every run's value;
* paired comparisons (:class:`~motlee_graph.experiments.PairedDifference`): :func:`plot_paired_differences`
  (each log's difference against the reference method, with the mean and its 95 % interval).

:func:`plot_runs` (the library side of ``motlee-graph plot``) scores replay outputs of one log with
:func:`motlee_graph.evaluation.evaluate` and writes the three time-series figures, one line per output.

From a ComparisonResult the time-series plots use one log's runs (``log``, default the first log), one line per
method. Times are seconds since the log's first frame (the first window's end minus the window length, or the
first alignment message's stamp, whichever is earlier).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..evaluation import NEES_BOUND, EvaluationResult, evaluate
from ..experiments import METRIC_LABELS
from ..extras import require
from ..io import read_run_metadata
from ..io.frames import config_path
from ..outputs import atomic_open, check_outputs

__all__ = [
    "METHOD_COLORS",
    "PlotResult",
    "nees_band",
    "plot_alignment_errors",
    "plot_alignment_histogram",
    "plot_counts_vs_parameter",
    "plot_family_means",
    "plot_mota_vs_parameter",
    "plot_mota_vs_sigma",
    "plot_nees",
    "plot_runs",
    "plot_window_mota",
    "run_label",
]

logger = logging.getLogger(__name__)

METHOD_COLORS = {
    "graph": "#1f77b4",
    "graph-nocov": "#9ecae1",
    "arun": "#ff7f0e",
    "arun-noreactive": "#fdbe85",
    "none": "#7f7f7f",
    "groundtruth": "#2ca02c",
}
"""Fixed colours of the methods; other labels cycle through matplotlib's tab10."""

_OTHER_COLORS = ("#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
_FIGSIZE = (6.4, 3.6)
_DPI = 100
_NEES_FLOOR = 1e-3
_FIGURES = ("window_mota.png", "alignment_error.png", "nees.png")  # what plot_runs writes
"""plot_nees draws NEES values (and their means) below this at this value, on its log axis."""


# ---------------------------------------------------------------------------------------------- helpers


def _figure(rows: int = 1, cols: int = 1, height: float | None = None, width: float | None = None):
    require("matplotlib", "viz", "plotting")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width or _FIGSIZE[0], height or _FIGSIZE[1]), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, cols, squeeze=False)
    return figure, axes


def _save(figure, path) -> Path:
    path = Path(path)
    with atomic_open(path, "wb") as stream:  # a figure is there whole or not at all
        figure.savefig(stream, format="png", dpi=_DPI)
    return path


def _color(name: str, index: int) -> str:
    method = name.split()[-1]
    return METHOD_COLORS.get(name, METHOD_COLORS.get(method, _OTHER_COLORS[index % len(_OTHER_COLORS)]))


def _runs(results) -> list:
    from ..experiments import ComparisonResult

    if isinstance(results, ComparisonResult):
        return list(results.runs)
    return list(results)


def _evaluations(results, log: str | Path | None = None) -> dict[str, EvaluationResult]:
    """Name -> EvaluationResult for the time-series plots."""
    from ..experiments import ComparisonResult, RunResult

    if isinstance(results, EvaluationResult):
        return {Path(results.output_path).stem: results}
    if isinstance(results, Mapping):
        return dict(results)
    items = list(results.runs) if isinstance(results, ComparisonResult) else list(results)
    if not items:
        raise ValueError("nothing to plot: no results")
    if all(isinstance(item, EvaluationResult) for item in items):
        return {Path(item.output_path).stem: item for item in items}
    if not all(isinstance(item, RunResult) for item in items):
        raise TypeError("expected EvaluationResult(s), RunResult(s), a ComparisonResult or a mapping")
    chosen = str(log) if log is not None else items[0].log
    runs = [r for r in items if r.log == chosen]
    if not runs:
        raise ValueError(f"no runs on log {chosen}")
    several_labels = len({r.label for r in runs}) > 1
    return {(f"{r.label} {r.method}" if several_labels else r.method): r.evaluation for r in runs}


def _start(evaluations: Mapping[str, EvaluationResult]) -> float:
    starts = []
    for result in evaluations.values():
        if result.team.window_end_stamps:
            starts.append(result.team.window_end_stamps[0] - result.window_seconds)
        if result.alignment_series:
            starts.append(min(s.stamp for s in result.alignment_series))
    return min(starts) if starts else 0.0


def _x_value(run, parameter: str) -> float | None:
    value = run.spec.param(parameter)
    if value is not None:
        return value
    try:
        return float(run.label.split("=")[-1])
    except ValueError:
        return None


def _by_parameter(results, parameter: str) -> dict[str, dict[float, list]]:
    """method -> x -> runs."""
    table: dict[str, dict[float, list]] = {}
    for run in _runs(results):
        x = _x_value(run, parameter)
        if x is None:
            raise ValueError(f"run {run.index} ({run.label!r}) has no parameter {parameter!r} and no numeric label")
        table.setdefault(run.method, {}).setdefault(x, []).append(run)
    if not table:
        raise ValueError("nothing to plot: no runs")
    return table


def _finite(values) -> np.ndarray:
    array = np.asarray([v for v in values if v is not None], dtype=float)
    return array[np.isfinite(array)]


def _mean_and_range(runs, metric: str) -> tuple[float, float, float]:
    values = _finite(getattr(r.metrics, metric) for r in runs)
    if not len(values):
        return math.nan, math.nan, math.nan
    return float(values.mean()), float(values.min()), float(values.max())


def _parameter_label(parameter: str) -> str:
    return {"sigma_t": "initial alignment error sigma_t [m]"}.get(parameter, parameter)


# ---------------------------------------------------------------------------------------------- sweeps


def plot_mota_vs_parameter(results, path, parameter: str = "sigma_t", title: str | None = None) -> Path:
    """Team MOTA vs ``parameter`` per method: the mean over the runs at each value, with their min-max range
    shaded; dashed reference lines at MOTA 0.5 and 0."""
    table = _by_parameter(results, parameter)
    figure, axes = _figure()
    ax = axes[0, 0]
    for index, (method, by_x) in enumerate(table.items()):
        xs = sorted(by_x)
        stats = np.array([_mean_and_range(by_x[x], "mota") for x in xs])
        color = _color(method, index)
        ax.plot(xs, stats[:, 0], marker="o", color=color, label=method)
        if any(len(by_x[x]) > 1 for x in xs):
            ax.fill_between(xs, stats[:, 1], stats[:, 2], color=color, alpha=0.15, linewidth=0)
    for level in (0.5, 0.0):
        ax.axhline(level, color="black", linestyle="--", linewidth=0.8, alpha=0.6)
    ax.set_xlabel(_parameter_label(parameter))
    ax.set_ylabel("team MOTA")
    ax.set_title(title or f"MOTA vs {parameter}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(figure, path)


def plot_mota_vs_sigma(results, path, title: str | None = None) -> Path:
    """:func:`plot_mota_vs_parameter` with ``parameter="sigma_t"``."""
    return plot_mota_vs_parameter(results, path, "sigma_t", title)


def plot_counts_vs_parameter(results, path, parameter: str = "sigma_t", title: str | None = None) -> Path:
    """False positives, misses (FN) and identity switches (team sums, mean over runs) vs ``parameter``."""
    table = _by_parameter(results, parameter)
    figure, axes = _figure(1, 3, height=3.0)
    metrics = (("false_positives", "FP"), ("misses", "FN"), ("switches", "IDSW"))
    for ax, (metric, name) in zip(axes[0], metrics, strict=True):
        for index, (method, by_x) in enumerate(table.items()):
            xs = sorted(by_x)
            ys = [_mean_and_range(by_x[x], metric)[0] for x in xs]
            ax.plot(xs, ys, marker="o", markersize=3, color=_color(method, index), label=method)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(parameter)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("count (team, mean over runs)")
    axes[0, 0].legend(fontsize=7)
    if title:
        figure.suptitle(title, fontsize=10)
    return _save(figure, path)


_FAMILY_METRICS = ("mota", "idf1", "translation_median", "heading_median_deg")


def plot_family_means(
    results, path, families: Sequence[str] | None = None, metrics: Sequence[str] = _FAMILY_METRICS, title=None
) -> Path:
    """One panel per metric (default team MOTA, IDF1, median translation and heading alignment errors): per
    family (a run's label, e.g. a scenario family of ``motlee-graph benchmark``) a bar per method at the mean
    over the family's runs, with every run's value as a dot. ``families`` sets their order (default: as they
    first appear)."""
    runs = _runs(results)
    if not runs:
        raise ValueError("nothing to plot: no runs")
    families = list(families) if families is not None else list(dict.fromkeys(r.label for r in runs))
    methods = list(dict.fromkeys(r.method for r in runs))
    width = 0.8 / len(methods)
    figure, axes = _figure(len(metrics), 1, height=1.9 * len(metrics) + 0.6, width=max(6.4, 0.9 * len(families)))
    for ax, metric in zip(axes[:, 0], metrics, strict=True):
        for index, method in enumerate(methods):
            color = _color(method, index)
            offset = (index - (len(methods) - 1) / 2) * width
            for x, family in enumerate(families):
                values = _finite(getattr(r.metrics, metric) for r in runs if r.label == family and r.method == method)
                if not len(values):
                    continue
                ax.bar(
                    x + offset, values.mean(), width=width, color=color, alpha=0.75, label=method if x == 0 else None
                )
                ax.plot(np.full(len(values), x + offset), values, ".", color="black", markersize=2.5)
        ax.set_ylabel(METRIC_LABELS.get(metric, metric), fontsize=8)
        ax.set_xticks(np.arange(len(families)))
        ax.set_xticklabels(families if ax is axes[-1, 0] else [], fontsize=7, rotation=20, ha="right")
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].legend(fontsize=7, ncols=len(methods))
    axes[0, 0].set_title(title or "means per family (bars) and every log (dots)", fontsize=10)
    return _save(figure, path)


# ---------------------------------------------------------------------------------------------- series


def plot_window_mota(results, path, log: str | Path | None = None, title: str | None = None) -> Path:
    """Team 10 s sliding-window MOTA over time (window end), one line per method."""
    evaluations = _evaluations(results, log)
    start = _start(evaluations)
    figure, axes = _figure()
    ax = axes[0, 0]
    for index, (name, result) in enumerate(evaluations.items()):
        stamps = np.asarray(result.team.window_end_stamps, dtype=float)
        mota = np.asarray(result.team.window_mota, dtype=float)
        ax.plot(stamps - start, mota, color=_color(name, index), label=name, linewidth=1.2)
    for level in (0.5, 0.0):
        ax.axhline(level, color="black", linestyle="--", linewidth=0.8, alpha=0.6)
    window = next(iter(evaluations.values())).window_seconds
    ax.set_xlabel("time [s] (window end)")
    ax.set_ylabel(f"team MOTA ({window:g} s window)")
    ax.set_title(title or "sliding-window MOTA")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(figure, path)


def _samples(result: EvaluationResult, start: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Time-ordered (t, translation, heading_deg, nees) of every alignment message."""
    series = sorted(result.alignment_series, key=lambda s: (s.stamp, s.robot, s.neighbor))
    t = np.array([s.stamp - start for s in series], dtype=float)
    return (
        t,
        np.array([s.translation for s in series], dtype=float),
        np.array([s.heading_deg for s in series], dtype=float),
        np.array([s.nees for s in series], dtype=float),
    )


def _binned_median(t: np.ndarray, values: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    if not len(t):
        return t, values
    bins = np.floor(t / width).astype(int)
    keys = np.unique(bins)
    return (keys + 0.5) * width, np.array([np.median(values[bins == k]) for k in keys])


def plot_alignment_errors(
    results, path, log: str | Path | None = None, bin_seconds: float = 1.0, title: str | None = None
) -> Path:
    """Heading error [deg] and translation error [m] over time, one line per method: the median over the
    ordered pairs' messages in each ``bin_seconds`` bin."""
    evaluations = _evaluations(results, log)
    start = _start(evaluations)
    figure, axes = _figure(2, 1, height=4.4)
    for index, (name, result) in enumerate(evaluations.items()):
        t, translation, heading, _ = _samples(result, start)
        color = _color(name, index)
        axes[0, 0].plot(*_binned_median(t, heading, bin_seconds), color=color, label=name, linewidth=1.2)
        axes[1, 0].plot(*_binned_median(t, translation, bin_seconds), color=color, label=name, linewidth=1.2)
    axes[0, 0].set_ylabel("heading error [deg]")
    axes[1, 0].set_ylabel("translation error [m]")
    axes[1, 0].set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(title or f"alignment error (median over pairs, {bin_seconds:g} s bins)", fontsize=10)
    return _save(figure, path)


def plot_alignment_histogram(
    results, path, log: str | Path | None = None, bins: int = 30, title: str | None = None
) -> Path:
    """Histograms of the translation [m] and heading [deg] errors of every alignment message, per method."""
    evaluations = _evaluations(results, log)
    figure, axes = _figure(1, 2, height=3.0)
    data = {name: _samples(result, 0.0) for name, result in evaluations.items()}
    for column, (ax, label) in enumerate(zip(axes[0], ("translation error [m]", "heading error [deg]"), strict=True)):
        values = [d[1 + column] for d in data.values()]
        finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.array([])
        top = float(finite.max()) if len(finite) and finite.max() > 0 else 1.0
        edges = np.linspace(0.0, top, bins + 1)
        for index, (name, samples) in enumerate(zip(data, values, strict=True)):
            ax.hist(samples[np.isfinite(samples)], bins=edges, histtype="step", color=_color(name, index), label=name)
        ax.set_xlabel(label)
        ax.set_ylabel("messages")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    figure.suptitle(title or "alignment errors", fontsize=10)
    return _save(figure, path)


def nees_band(samples: int, dof: int = 3, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided ``confidence`` band of the mean of ``samples`` independent chi-square(``dof``) NEES values:
    ``[chi2.ppf(a/2, dof N) / N, chi2.ppf(1 - a/2, dof N) / N]`` with ``a = 1 - confidence``."""
    from scipy.stats import chi2

    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    alpha = 1.0 - confidence
    n = int(samples)
    return float(chi2.ppf(alpha / 2, dof * n) / n), float(chi2.ppf(1 - alpha / 2, dof * n) / n)


def plot_nees(results, path, log: str | Path | None = None, average: int = 10, title: str | None = None) -> Path:
    """NEES of every alignment message over time (points; messages with a singular covariance are left out),
    and its running mean over ``average`` consecutive messages (line), per method; log scale. Dashed: the
    per-sample 95 % chi-square bound for 3 dof (7.815) and the ideal mean 3; shaded: the two-sided 95 % band
    of a mean over ``average`` samples, chi2(3N)/N (:func:`nees_band`). Points and means below 1e-3 are drawn
    at 1e-3, so that a near-zero start does not squash the log axis."""
    evaluations = _evaluations(results, log)
    start = _start(evaluations)
    figure, axes = _figure()
    ax = axes[0, 0]
    low, high = nees_band(average)
    ax.axhspan(low, high, color="green", alpha=0.12, linewidth=0, label=f"95 % band, mean of {average}")
    ax.axhline(NEES_BOUND, color="black", linestyle="--", linewidth=0.8, label=f"95 % bound {NEES_BOUND}")
    ax.axhline(3.0, color="black", linestyle=":", linewidth=0.8)
    plotted = False
    for index, (name, result) in enumerate(evaluations.items()):
        t, _, _, nees = _samples(result, start)
        keep = np.isfinite(nees)
        t, nees = t[keep], nees[keep]
        if not len(nees):
            continue
        plotted = True
        color = _color(name, index)
        ax.scatter(t, np.maximum(nees, _NEES_FLOOR), s=3, color=color, alpha=0.3, linewidths=0)
        if len(nees) >= average:
            kernel = np.ones(average) / average
            t_mean, mean = t[average - 1 :], np.convolve(nees, kernel, mode="valid")
        else:
            t_mean, mean = t, np.cumsum(nees) / np.arange(1, len(nees) + 1)
        ax.plot(t_mean, np.maximum(mean, _NEES_FLOOR), color=color, label=name, linewidth=1.2)
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("NEES (3 dof)")
    ax.set_title(title or "alignment NEES" + ("" if plotted else " (no invertible covariances)"), fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return _save(figure, path)


def plot_paired_differences(
    differences, path, names: list[str] | None = None, title: str | None = None, xlabel: str = "log"
) -> Path:
    """Per-log differences against the reference (:class:`~motlee_graph.experiments.PairedDifference`, one
    per method, same metric), as bars per log, with each method's mean (solid) and its 95 % t interval
    (shaded). ``names`` label the logs (default 0, 1, ...). Zero, the reference, is the dashed line."""
    differences = list(differences)
    if not differences:
        raise ValueError("no paired differences to plot")
    metrics = {d.metric for d in differences}
    references = {d.reference for d in differences}
    if len(metrics) != 1 or len(references) != 1:
        raise ValueError(f"one metric and one reference per plot, got {sorted(metrics)} against {sorted(references)}")
    (metric,), (reference,) = metrics, references
    figure, axes = _figure()
    ax = axes[0, 0]
    ax.axhline(0.0, color="black", linestyle="--", linewidth=0.8, label=reference)
    count = max(len(d.differences) for d in differences)
    width = 0.8 / len(differences)
    for index, difference in enumerate(differences):
        color = _color(difference.method, index)
        x = np.arange(len(difference.differences)) + (index - (len(differences) - 1) / 2) * width
        ax.bar(x, difference.differences, width=width, color=color, alpha=0.7, label=difference.method)
        if math.isfinite(difference.mean):
            ax.axhline(difference.mean, color=color, linewidth=1.2)
        low, high = difference.interval
        if math.isfinite(low) and math.isfinite(high):
            ax.axhspan(low, high, color=color, alpha=0.12, linewidth=0)
    ax.set_xticks(np.arange(count))
    ax.set_xticklabels(names if names is not None else [str(n) for n in range(count)], fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"{METRIC_LABELS.get(metric, metric)}: method - {reference}")
    ax.set_title(title or f"{metric} against {reference}, log by log (mean, 95 % interval)", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    return _save(figure, path)


# ---------------------------------------------------------------------------------------------- replay outputs


@dataclass(frozen=True)
class PlotResult:
    """What :func:`plot_runs` wrote."""

    paths: tuple[Path, ...]
    """The PNGs written: ``window_mota.png``, then ``alignment_error.png`` and ``nees.png`` unless skipped."""
    labels: tuple[str, ...]
    """The line label of every replay output, in the order the outputs were given."""
    outputs: tuple[Path, ...]
    """The replay outputs, in the order given."""
    skipped: tuple[str, ...] = ()
    """One note per figure not drawn: its file name and why."""


def run_label(output: str | Path) -> str:
    """The method of a replay output, for a legend: the ``method`` its writer recorded in it
    (:func:`~motlee_graph.io.read_run_metadata`), else the ``method`` key of the ``OUT.config.yaml`` beside it
    when that file exists and names one, otherwise the file stem of OUT."""
    output = Path(output)
    recorded = read_run_metadata(output).get("method", "").strip() if output.is_file() else ""
    if recorded:
        return recorded
    config = config_path(output)
    if config.is_file():
        try:
            data = yaml.safe_load(config.read_text())
        except (OSError, yaml.YAMLError) as error:
            logger.warning("%s is not readable (%s); labelling %s by its file name", config, error, output)
            data = None
        method = data.get("method") if isinstance(data, Mapping) else None
        if isinstance(method, str) and method.strip():
            return method.strip()
    return output.stem


def _unique_labels(outputs: Sequence[Path]) -> list[str]:
    """:func:`run_label` of every output; a label shared by several outputs gets the file stem appended, or
    (same stem in two directories) the path as given, or (one file given twice) the path and a number."""
    methods = [run_label(output) for output in outputs]
    labels = list(methods)
    for suffix in (lambda output, n: output.stem, lambda output, n: str(output), lambda output, n: f"{output} #{n}"):
        counts = Counter(labels)
        if max(counts.values()) == 1:
            break
        seen: Counter[str] = Counter()
        renamed = []
        for method, label, output in zip(methods, labels, outputs, strict=True):
            if counts[label] > 1:
                seen[label] += 1
                label = f"{method} ({suffix(output, seen[label])})"
            renamed.append(label)
        labels = renamed
    return labels


def _check_scenarios(log: Path, outputs: Sequence[Path]) -> None:
    """Every output's /scenario robots are LOG's (read from the headers only, before any scoring)."""
    from ..io import LogReader

    robots = LogReader(log).scenario.robots
    for output in outputs:
        theirs = LogReader(output, groundtruth=False).scenario.robots
        if theirs != robots:
            raise ValueError(
                f"{output} is not a replay output of {log}: its /scenario robots are {list(theirs)}, "
                f"those of {log} are {list(robots)}"
            )


def plot_runs(
    log: str | Path,
    outputs: Sequence[str | Path],
    output_dir: str | Path,
    *,
    window_seconds: float = 10.0,
    match_distance: float = 1.0,
    progress: bool = False,
) -> PlotResult:
    """Score replay outputs of one log and draw the paper-style figures, one line per output (the library
    side of ``motlee-graph plot``).

    Every output is scored with :func:`motlee_graph.evaluation.evaluate` against ``log`` and labelled by
    :func:`run_label` (a label shared by several outputs gets the file stem appended). Writes into
    ``output_dir`` (created if needed): ``window_mota.png`` (:func:`plot_window_mota`), and, when some output
    has alignment messages, ``alignment_error.png`` (:func:`plot_alignment_errors`) and ``nees.png``
    (:func:`plot_nees`); otherwise those two are skipped with a note in :attr:`PlotResult.skipped`.

    Args:
        log: LOG, the input log with ground truth.
        outputs: replay outputs of LOG (``motlee-graph replay LOG --method M --output OUT.mcap``).
        output_dir: directory of the PNGs.
        window_seconds: length of the sliding MOTA windows [s].
        match_distance: CLEAR MOT match distance [m].
        progress: show a progress bar over the outputs (stderr).

    Raises:
        MissingExtra: matplotlib is not installed (``pip install 'motlee_graph[viz]'``).
        FileNotFoundError: LOG or an output does not exist (named).
        ValueError: no outputs, or an output's /scenario robots differ from LOG's (both files named), or
            :func:`~motlee_graph.evaluation.evaluate` rejects an output.
    """
    # long mostly by its docstring (the library side of a CLI command); the body scores, then draws
    require("matplotlib", "viz", "motlee-graph plot")
    from tqdm import tqdm

    log = Path(log)
    outputs = tuple(Path(output) for output in outputs)
    if not outputs:
        raise ValueError("no replay outputs to plot")
    if not log.is_file():
        raise FileNotFoundError(f"input log not found: {log}")
    for output in outputs:
        if not output.is_file():
            raise FileNotFoundError(f"replay output not found: {output}")
    _check_scenarios(log, outputs)
    directory = Path(output_dir)
    check_outputs([directory / name for name in _FIGURES], [log, *outputs])  # before the scoring
    labels = _unique_labels(outputs)

    evaluations: dict[str, EvaluationResult] = {}
    bar = tqdm(total=len(outputs), desc="evaluate", unit="output", disable=not progress, leave=False)
    try:
        for label, output in zip(labels, outputs, strict=True):
            bar.set_postfix_str(label)
            evaluations[label] = evaluate(log, output, match_distance=match_distance, window_seconds=window_seconds)
            bar.update()
    finally:
        bar.close()

    directory.mkdir(parents=True, exist_ok=True)
    paths = [plot_window_mota(evaluations, directory / "window_mota.png", title=f"sliding-window MOTA, {log.name}")]
    skipped: list[str] = []
    if any(result.alignment_series for result in evaluations.values()):
        paths.append(plot_alignment_errors(evaluations, directory / "alignment_error.png"))
        paths.append(plot_nees(evaluations, directory / "nees.png"))
    else:
        why = "no output has frame-alignment messages (/<robot>/alignment/<neighbor>)"
        skipped += [f"alignment_error.png: {why}", f"nees.png: {why}"]
    return PlotResult(paths=tuple(paths), labels=tuple(labels), outputs=outputs, skipped=tuple(skipped))
