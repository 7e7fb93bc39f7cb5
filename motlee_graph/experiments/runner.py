"""Comparison runner: replay (log, method) jobs, score them, and aggregate them into a
:class:`~.report.ComparisonResult`.

* :func:`compare` replays every method on every log and aggregates per method over the logs.
* :func:`sweep` runs a general list of :class:`RunSpec` jobs (label, log, method, config, parameters), e.g. the
  static experiment (several logs per initial-alignment error sigma_t), and aggregates per (label, method).
* :func:`run_jobs` is the engine under both: each job is replayed with :func:`motlee_graph.replay.replay`
  (output to a temporary or given directory) and scored with :func:`motlee_graph.evaluation.evaluate`
  (:func:`run_job`), serially or on an engine (:func:`run_pool`), with a progress bar over the frames.

The aggregates and paired comparisons are in :mod:`.statistics`, the reports in :mod:`.report`, the engines in
:mod:`.engines`.

By default jobs run in parallel across processes of this machine (:class:`~.engines.LocalPool`, ``jobs``
workers, default the number of CPUs; ``jobs=1`` runs them serially in this process); ``engine=`` runs them on a
cluster instead (:class:`~.engines.DaskEngine`). A replay is a deterministic function of its log and config, and
results are returned in job order, so the numbers depend neither on ``jobs`` nor on the engine (only the wall
times do). Local workers are started with the ``forkserver`` method (``spawn`` where that is unavailable), so a
script that calls these functions must guard its entry point with ``if __name__ == "__main__":``. Since the
parallelism is across runs, each local worker sets ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and
``MKL_NUM_THREADS`` to 1 (unless they are set) before it imports the replay code: this module, :mod:`.engines`,
:mod:`.statistics` and the package's ``__init__`` import nothing heavy at the top (:mod:`.report`, which imports
the evaluation, is imported only where a result is built).
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .engines import Engine, LocalPool
from .statistics import RunMetrics, summarise

if TYPE_CHECKING:
    from .report import ComparisonResult

__all__ = [
    "RunFailed",
    "RunResult",
    "RunSpec",
    "compare",
    "count_frames",
    "run_job",
    "run_jobs",
    "run_pool",
    "sweep",
]


class RunFailed(RuntimeError):
    """A job failed; the message names the job (index, label, log, method) and the cause."""

    @classmethod
    def of(cls, index: int, spec: RunSpec, error: BaseException, hint: str = "") -> RunFailed:
        """The failure of job ``index`` (``spec``) with ``error`` (raised here or on an engine's worker); a dead
        worker process (``BrokenProcessPool``) gets a hint at how to see the run's own error, and ``hint`` (an
        engine's, e.g. about a dead Dask worker) is added as given."""
        message = f"run {index} (label {spec.label!r}, {spec.log} with {spec.method}) failed: {error}"
        if isinstance(error, BrokenProcessPool):
            message += (
                " (a worker process died, e.g. killed or out of memory; jobs=1 runs in this process and shows"
                " the run's own error)"
            )
        return cls(message + hint)


@dataclass(frozen=True)
class RunSpec:
    """One job: replay ``log`` with ``method`` and ``config``.

    Attributes:
        label: the job's group (e.g. ``"sigma_t=0.5"``); runs with the same label and method are aggregated
            together by :func:`sweep`.
        log: the input log, with ground truth (it is scored).
        method: one of :data:`motlee_graph.replay.METHODS`.
        config: YAML path, mapping or :class:`~motlee_graph.config.Config`; None for the defaults.
        params: numeric parameters of the job, e.g. ``{"sigma_t": 0.5}``, kept as sorted (name, value) pairs;
            the plots use them as the x axis.
    """

    label: str
    log: str | Path
    method: str
    config: Any = None
    params: Any = ()

    def __post_init__(self):
        from ..replay import METHODS

        if self.method not in METHODS:
            raise ValueError(f"RunSpec {self.label!r}: unknown method {self.method!r}; choose one of {METHODS}")
        object.__setattr__(self, "log", str(self.log))
        items = self.params.items() if isinstance(self.params, Mapping) else self.params
        object.__setattr__(self, "params", tuple(sorted((str(k), float(v)) for k, v in items)))

    def param(self, name: str, default: float | None = None) -> float | None:
        """The value of parameter ``name`` (``default`` when the job has none)."""
        return dict(self.params).get(name, default)


@dataclass(frozen=True)
class RunResult:
    """One scored run: its job, where its output went (None when it was written to a temporary directory
    that is gone), the headline metrics, the full evaluation (with its series, for plots) and the replay's
    summary."""

    index: int
    spec: RunSpec
    output: str | None
    metrics: RunMetrics
    evaluation: Any = field(repr=False)
    replay: Any = field(repr=False)

    @property
    def label(self) -> str:
        return self.spec.label

    @property
    def log(self) -> str:
        return self.spec.log

    @property
    def method(self) -> str:
        return self.spec.method


# ---------------------------------------------------------------------------------------------- running


def _output_name(index: int, spec: RunSpec) -> str:
    log = Path(spec.log).stem
    name = f"{log}-{spec.method}" if spec.label == log else f"{spec.label}-{log}-{spec.method}"
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")
    return f"{index:04d}-{stem}.mcap"


_TICK = 25
"""Frames a worker replays between two progress messages (the bar moves a few times a second)."""


def run_job(index: int, spec: RunSpec, config, out_dir: str | Path | None, keep: bool, ticks=None) -> RunResult:
    """Replay and score job ``index`` (in a worker process, or in this one when serial), with ``config``
    (the job's loaded :class:`~motlee_graph.config.Config`), into ``out_dir``; ``keep``: the result names the
    output (else it is in a directory that will be removed). ``out_dir`` None (not with ``keep``): a temporary
    directory where the job runs, removed when it is scored (a remote engine's worker cannot see this one's).

    ``ticks`` (a queue, or a callable) receives the number of frames replayed since the last report."""
    from ..evaluation import evaluate
    from ..replay import replay

    if out_dir is None:
        if keep:
            raise ValueError(f"run {index} ({spec.log} with {spec.method}): an output that is kept needs out_dir")
        with tempfile.TemporaryDirectory(prefix="motlee-job-") as scratch:
            return run_job(index, spec, config, scratch, False, ticks)

    report = getattr(ticks, "put", ticks)
    count = [0]

    def tick(*_):
        count[0] += 1
        if count[0] == _TICK:
            report(count[0])
            count[0] = 0

    output = Path(out_dir) / _output_name(index, spec)
    result = replay(spec.log, spec.method, output, config, on_frame=tick if report else None)
    if report and count[0]:
        report(count[0])
    evaluation = evaluate(spec.log, output)
    metrics = RunMetrics.from_evaluation(evaluation, result.wall_time)
    return RunResult(index, spec, str(output) if keep else None, metrics, evaluation, result)


def count_frames(log: str | Path) -> int | None:
    """Frames in a log, from its MCAP statistics (the odometry topic with the most messages); None if the file
    has no statistics. Only sizes the progress bar."""
    from mcap.reader import make_reader

    try:
        with open(log, "rb") as stream:
            summary = make_reader(stream).get_summary()
    except Exception:  # the replay itself reports a broken file, with its own error
        return None
    if summary is None or summary.statistics is None:
        return None
    counts = summary.statistics.channel_message_counts
    frames = [counts.get(cid, 0) for cid, ch in summary.channels.items() if ch.topic.endswith("/odometry")]
    return max(frames, default=None)


def run_jobs(
    specs: Iterable[RunSpec],
    *,
    jobs: int | None = None,
    progress: bool = False,
    out_dir: str | Path | None = None,
    engine: Engine | None = None,
) -> tuple[RunResult, ...]:
    """Replay and score every job; returns the runs in job order.

    Args:
        specs: the jobs.
        jobs: worker processes of the local pool (default: the number of CPUs; 1: serially in this process).
            Not with a remote engine, whose workers set its parallelism.
        progress: show a tqdm progress bar over the runs (stderr).
        out_dir: keep the outputs (``OUT.mcap`` and ``OUT.config.yaml`` per run) in this directory; None writes
            them to a temporary directory that is removed afterwards.
        engine: where the jobs run (:mod:`.engines`); None: the local pool, or this process when ``jobs`` is 1.

    Raises:
        RunFailed: a job failed (the remaining ones are cancelled).
        EngineError: the engine cannot run jobs (e.g. its scheduler is unreachable).
        FileNotFoundError: a log does not exist.
        ValueError: ``jobs`` with a remote engine; a relative path with a remote engine.
    """
    from tqdm import tqdm

    from ..config import load_config

    specs = list(specs)
    if engine is not None and engine.remote and jobs is not None:
        raise ValueError(
            f"jobs={jobs} sets the local pool's processes; the {engine.name} engine runs as many jobs at once as"
            " its workers have threads"
        )
    for spec in specs:
        if not Path(spec.log).exists():
            raise FileNotFoundError(f"log file not found: {spec.log} (job {spec.label!r}, method {spec.method})")
    configs = [load_config(spec.config) for spec in specs]  # fail here, not in a worker
    workers = _effective_jobs(jobs, len(specs))
    with tempfile.TemporaryDirectory(prefix="motlee-compare-") as scratch:
        directory = Path(out_dir) if out_dir is not None else Path(scratch)
        keep = out_dir is not None
        _check_paths(engine, specs, directory, keep)  # before anything is made
        directory.mkdir(parents=True, exist_ok=True)
        sizes = [count_frames(spec.log) for spec in specs] if progress else []
        total = sum(sizes) if sizes and None not in sizes else None
        bar = tqdm(total=total, desc=f"compare ({len(specs)} runs)", unit="frame", disable=not progress, leave=False)
        try:
            if workers == 1 and engine is None:
                results = _run_serial(specs, configs, str(directory), keep, bar.update)
            else:
                bar_or_none = bar if progress else None
                results = run_pool(specs, configs, workers, str(directory), keep, bar_or_none, engine=engine)
        finally:
            bar.close()
    return tuple(results)


def _run_serial(specs: Sequence[RunSpec], configs: Sequence, directory: str, keep: bool, ticks) -> list[RunResult]:
    """:func:`run_job` of every job in this process, in order; the first failure stops the others."""
    results = []
    for index, (spec, config) in enumerate(zip(specs, configs, strict=True)):
        try:
            results.append(run_job(index, spec, config, directory, keep, ticks))
        except Exception as error:
            raise RunFailed.of(index, spec, error) from error
    return results


def _check_paths(engine: Engine | None, specs: Sequence[RunSpec], directory: Path, keep: bool) -> None:
    """A remote engine's worker resolves a path on its own machine: every log, and the output directory when
    the outputs are kept, must be absolute (and on a filesystem the workers share)."""
    if engine is None or not engine.remote:
        return
    where = "put it on a filesystem every worker sees, at the same path"
    for index, spec in enumerate(specs):
        if not Path(spec.log).is_absolute():
            raise ValueError(
                f"run {index} (label {spec.label!r}, {spec.log} with {spec.method}): the {engine.name} engine needs"
                f" an absolute log path ({where})"
            )
    if keep and not directory.is_absolute():
        raise ValueError(f"the {engine.name} engine needs an absolute output directory, got {directory} ({where})")


def run_pool(
    specs: Sequence[RunSpec],
    configs: Sequence,
    workers: int,
    directory: str | Path,
    keep: bool,
    bar=None,
    *,
    engine: Engine | None = None,
) -> list[RunResult]:
    """:func:`run_job` of every job on ``engine`` (default: a :class:`~.engines.LocalPool` of ``workers``
    processes; a remote engine ignores ``workers``); returns the runs in job order. With a ``bar`` (anything with
    ``update(n)``), jobs report frames through the engine, which are drained between completions. A remote
    engine needs absolute paths (checked) and, when the outputs are not kept, scores each run in a temporary
    directory of its worker instead of ``directory``.

    Raises:
        RunFailed: a job failed (the pending ones are cancelled); the message names the job (index, label, log,
            method) and the worker's error.
        EngineError: the engine cannot run jobs.
        ValueError: a relative path with a remote engine.
    """
    engine = LocalPool() if engine is None else engine
    _check_paths(engine, specs, Path(directory), keep)
    target = str(directory) if keep or not engine.remote else None
    results: list[RunResult | None] = [None] * len(specs)
    with engine.session(workers, bar is not None) as session:

        def report_frames() -> None:
            frames = session.drain()
            if bar is not None and frames:
                bar.update(frames)

        futures = {
            session.executor.submit(run_job, index, spec, config, target, keep, session.ticks): index
            for index, (spec, config) in enumerate(zip(specs, configs, strict=True))
        }
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.25 if bar is not None else None, return_when=FIRST_COMPLETED)
            report_frames()
            for future in done:
                index = futures[future]
                error = CancelledError("cancelled by the engine") if future.cancelled() else future.exception()
                if error is not None:
                    for other in pending:
                        other.cancel()
                    raise RunFailed.of(index, specs[index], error, session.hint(error)) from error
                results[index] = future.result()
        report_frames()  # what arrived with the last completions
    return results


def compare(
    logs: Sequence[str | Path],
    methods: Sequence[str],
    config=None,
    jobs: int | None = None,
    progress: bool = False,
    out_dir: str | Path | None = None,
    engine: Engine | None = None,
) -> ComparisonResult:
    """Replay every method on every log, score each run, and aggregate per method over the logs.

    Args:
        logs: input logs with ground truth.
        methods: alignment methods (:data:`motlee_graph.replay.METHODS`).
        config: one config for every run (YAML path, mapping, Config or None).
        jobs, progress, out_dir, engine: see :func:`run_jobs`.
    """
    if not logs:
        raise ValueError("compare: no logs given")
    if not methods:
        raise ValueError("compare: no methods given")
    specs = [RunSpec(Path(log).stem, log, method, config) for log in logs for method in methods]
    runs = run_jobs(specs, jobs=jobs, progress=progress, out_dir=out_dir, engine=engine)
    return _result(runs, ("method",), jobs, engine)


def sweep(
    specs: Iterable[RunSpec],
    *,
    jobs: int | None = None,
    progress: bool = False,
    out_dir: str | Path | None = None,
    engine: Engine | None = None,
) -> ComparisonResult:
    """Run a general list of jobs and aggregate per (label, method), e.g. the static experiment::

    specs = [RunSpec(f"sigma_t={s}", log, m, params={"sigma_t": s})
             for s, logs in logs_by_sigma.items() for log in logs for m in ("graph", "arun")]
    result = sweep(specs, jobs=4)
    plot_mota_vs_parameter(result, "mota.png", parameter="sigma_t")
    """
    specs = list(specs)
    runs = run_jobs(specs, jobs=jobs, progress=progress, out_dir=out_dir, engine=engine)
    return _result(runs, ("label", "method"), jobs, engine)


def _result(
    runs: tuple[RunResult, ...], group_by: tuple[str, ...], jobs: int | None, engine: Engine | None
) -> ComparisonResult:
    """The comparison of ``runs``; its ``jobs`` is the local pool's processes (None on a remote engine, whose
    workers set the parallelism), its ``engine`` the engine's description."""
    from .report import ComparisonResult  # here: workers import this module, and the report imports numpy

    remote = engine is not None and engine.remote
    workers = None if remote else _effective_jobs(jobs, len(runs))
    name = "local" if engine is None else engine.describe()
    return ComparisonResult(runs, summarise(runs, group_by), group_by, workers, name)


def _effective_jobs(jobs: int | None, count: int) -> int:
    """Worker processes for ``count`` jobs: ``jobs`` (default the CPUs), at most one per job."""
    workers = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if workers < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    return min(workers, max(count, 1))
