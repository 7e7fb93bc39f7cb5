"""Logs of the benchmark matrix: every (family, variant) x seed, simulated once and cached by content.

:func:`generate_logs` draws each (family, variant, seed)'s scenario (:func:`.families.draw_scenario`) and
simulates it into ``DIR/<family>/<variant>/seed-<seed>-<digest>.mcap`` (``DIR/<family>/...`` for a family
without variants), where ``digest`` hashes the simulator's :data:`CACHE_VERSION`, the seed and the whole drawn
scenario (:meth:`.families.DrawnScenario.digest`). A log already there under its name is reused; a log of the
same (family, variant, seed) under another digest is stale (another duration, another family file, another
simulator) and is removed. Each log is written under a temporary name and renamed when complete, so an
interrupted run leaves no partial log that a rerun would take for a cached one. The folder layout is the one
:func:`motlee_graph.experiments.benchmark.logs_from_directory` reads (``--logs DIR``).

The matrix itself (replays, scores, tables) is :mod:`motlee_graph.experiments.benchmark`; this module only
makes its inputs.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from motlee_graph import __version__
from motlee_graph.config.loader import ConfigError
from motlee_graph.experiments.benchmark import BenchmarkLog

from .config import ScenarioConfig
from .families import DrawnScenario, Family, draw_scenario, family_names, load_family

__all__ = [
    "CACHE_VERSION",
    "DEFAULT_DURATION",
    "DEFAULT_FAMILIES",
    "DEFAULT_SEEDS",
    "GeneratedLogs",
    "SimulationFailed",
    "draw_matrix",
    "generate_logs",
    "select_families",
]

CACHE_VERSION = f"{__version__}+sim1"
"""Part of every cached log's digest: bump the suffix when a change to the simulator changes the logs it
writes for the same scenario and seed, so that cached logs are simulated again."""

DEFAULT_FAMILIES = ("static", "mobile", "clutter", "drift", "crowd", "unknown-start")
DEFAULT_SEEDS = 5
DEFAULT_DURATION = 60.0
"""[s] of every log of the default matrix (see docs/benchmark.md for what it costs)."""


@dataclass(frozen=True)
class GeneratedLogs:
    """The matrix's logs in order (family by family, seed by seed), how many were simulated and how many were
    reused from the cache, and the wall time [s] it took."""

    logs: tuple[BenchmarkLog, ...]
    simulated: int
    reused: int
    wall_time: float


def select_families(names: Sequence[str]) -> list[tuple[Family, str | None]]:
    """(family, variant) pairs for ``names``: a built-in family or a family YAML file (every variant), or
    ``family/variant`` (that variant only), in the order given, each once.

    Raises:
        ConfigError: an unknown family or variant.
    """
    selected: list[tuple[Family, str | None]] = []
    for name in names:
        if name.endswith((".yaml", ".yml")):
            family, variant = load_family(Path(name)), None
        else:
            family_name, _, variant = name.partition("/")
            if family_name not in family_names():
                raise ConfigError(f"unknown scenario family {family_name!r}; families: {', '.join(family_names())}")
            family = load_family(family_name)
            variant = variant or None
            if variant is not None and variant not in family.variants:
                known = ", ".join(family.variants) or "none"
                raise ConfigError(f"family {family_name!r} has no variant {variant!r}; variants: {known}")
        variants = [variant] if variant is not None else list(family.variants) or [None]
        for item in variants:
            if all((f.name, v) != (family.name, item) for f, v in selected):
                selected.append((family, item))
    return selected


def draw_matrix(
    names: Sequence[str], seeds: Sequence[int], duration: float | None = DEFAULT_DURATION
) -> list[DrawnScenario]:
    """Every selected (family, variant) (:func:`select_families`) for every seed, drawn with ``duration`` [s]
    (None: each family's own): family by family, seed by seed."""
    return [
        draw_scenario(family, seed, variant, duration=duration)
        for family, variant in select_families(names)
        for seed in seeds
    ]


def _log_path(directory: Path, drawn: DrawnScenario) -> Path:
    return directory.joinpath(*drawn.label.split("/"), f"seed-{drawn.seed}-{drawn.digest(CACHE_VERSION)}.mcap")


def _simulate_to(config: ScenarioConfig, seed: int, path: str) -> str:
    """Simulate into a temporary file beside ``path`` and rename it (in a worker process)."""
    from .simulate import simulate

    final = Path(path)
    partial = final.with_name(f".{final.name}.partial")
    try:
        simulate(config, seed, partial, validate=False)
        os.replace(partial, final)
    finally:
        partial.unlink(missing_ok=True)
    return path


class SimulationFailed(RuntimeError):
    """A log of the matrix could not be simulated; the message names its family, variant, seed and file."""


def _checked(call, drawn: DrawnScenario, path: Path):
    try:
        return call()
    except Exception as error:
        raise SimulationFailed(
            f"benchmark: simulating {drawn.label} seed {drawn.seed} into {path} failed: {error}"
        ) from error


def generate_logs(
    drawn: Sequence[DrawnScenario],
    directory: str | Path,
    *,
    jobs: int | None = None,
    progress: bool = False,
) -> GeneratedLogs:
    """The log of every drawn scenario in ``directory`` (module docstring), simulating those not cached, on
    ``jobs`` processes (default: the number of CPUs; 1: in this process), with a progress bar over the logs.

    Raises:
        SimulationFailed: a log could not be simulated (the others still pending are cancelled).
    """
    from tqdm import tqdm

    start = time.perf_counter()
    directory = Path(directory)
    paths = [_log_path(directory, item) for item in drawn]
    if len(set(paths)) != len(paths):
        raise ValueError("benchmark: a (family, variant, seed) is selected twice")
    missing = [(item, path) for item, path in zip(drawn, paths, strict=True) if not path.exists()]
    for item, path in missing:
        path.parent.mkdir(parents=True, exist_ok=True)
        for stale in path.parent.glob(f"seed-{item.seed}-*.mcap"):
            stale.unlink()
    workers = min((os.cpu_count() or 1) if jobs is None else int(jobs), max(len(missing), 1))
    bar = tqdm(
        total=len(missing), desc="simulate logs", unit="log", disable=not progress or not missing, file=sys.stderr
    )
    try:
        if workers <= 1:
            for item, path in missing:
                _checked(lambda item=item, path=path: _simulate_to(item.config, item.seed, str(path)), item, path)
                bar.update(1)
        else:
            context = multiprocessing.get_context(
                "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
            )
            with ProcessPoolExecutor(workers, mp_context=context) as pool:
                futures = [pool.submit(_simulate_to, item.config, item.seed, str(path)) for item, path in missing]
                try:
                    for future, (item, path) in zip(futures, missing, strict=True):
                        _checked(future.result, item, path)
                        bar.update(1)
                finally:
                    for future in futures:
                        future.cancel()
    finally:
        bar.close()
    logs = tuple(
        BenchmarkLog(item.label, str(path), item.seed, dict(item.values))
        for item, path in zip(drawn, paths, strict=True)
    )
    return GeneratedLogs(logs, len(missing), len(drawn) - len(missing), time.perf_counter() - start)
