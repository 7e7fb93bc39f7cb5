"""Engines that run the comparison runner's jobs (:func:`.runner.run_job` calls) somewhere.

* :class:`LocalPool`, the embedded default: a process pool on this machine (``concurrent.futures``, workers
  started with ``forkserver``, or ``spawn`` where that is unavailable, each limited to one BLAS/OpenMP thread).
* :class:`DaskEngine`: the workers of a running Dask distributed scheduler (extra ``motlee_graph[dask]``).

An engine opens one :class:`Session` per batch of jobs. The session holds the ``concurrent.futures.Executor``
the runner submits to, the ``ticks`` object a job reports its replayed frames through (it is pickled to where
the job runs and must work there), :attr:`Session.drain`, which collects the frames reported since its last
call, here, and :attr:`Session.hint`, which says what to do about a failure.

A remote engine (``remote`` true) may run a job on another machine. The runner then passes only absolute paths
(logs, and the output directory when outputs are kept, on a filesystem every worker sees at the same path), and
a run whose output is not kept goes to a temporary directory on its worker.

This module imports only the standard library at the top, like the runner: a local worker imports it before it
limits its threads, and a Dask worker unpickles :class:`_DaskTicks` from it.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from functools import partial
from typing import Any

__all__ = ["ENGINES", "DaskEngine", "Engine", "EngineError", "LocalPool", "Session", "make_engine"]

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class EngineError(RuntimeError):
    """An engine cannot run the jobs at all (scheduler unreachable, workers without motlee_graph, ...); the
    message names the engine and its address."""


@dataclass(frozen=True)
class Session:
    """One batch of jobs on an engine.

    Attributes:
        executor: where the runner submits its jobs.
        ticks: passed to every job as its ``ticks`` (None: no progress is reported).
        drain: the frames reported since the last call (0 when there is no progress).
        hint: what to add to the message of a job's failure (may be empty).
    """

    executor: Executor
    ticks: Any
    drain: Callable[[], int]
    hint: Callable[[BaseException], str]


class Engine:
    """Where jobs run. Subclasses set :attr:`name` and :attr:`remote` and implement :meth:`session`."""

    name = "engine"
    remote = False
    """True when a job may run on another machine (paths must be absolute, scratch space is the worker's)."""

    def describe(self) -> str:
        """The engine as the reports name it, e.g. ``"local"`` or ``"dask (tcp://10.0.0.1:8786)"``."""
        return self.name

    def session(self, workers: int, progress: bool):
        """A context manager giving a :class:`Session`; ``workers``: the processes of a local engine (a
        cluster's own workers set its parallelism); ``progress``: jobs report frames."""
        raise NotImplementedError


def _no_hint(_error: BaseException) -> str:
    return ""


# ------------------------------------------------------------------------------------------- local pool


def _limit_threads() -> None:
    """A local worker's initializer: the parallelism is across runs, so one BLAS/OpenMP thread per worker (unless
    the user set the variables), before the worker imports numpy."""
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


def _context():
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def _drain_queue(ticks) -> int:
    """Everything in ``ticks`` (a queue of frame counts, or None) now, added up; only this process reads it."""
    total = 0
    while ticks is not None and not ticks.empty():
        total += ticks.get()
    return total


class LocalPool(Engine):
    """A pool of ``workers`` processes on this machine; frames come back through a manager queue."""

    name = "local"

    @contextmanager
    def session(self, workers: int, progress: bool) -> Iterator[Session]:
        context = _context()
        with context.Manager() if progress else nullcontext() as manager:
            ticks = manager.Queue() if manager is not None else None
            with ProcessPoolExecutor(workers, mp_context=context, initializer=_limit_threads) as pool:
                yield Session(pool, ticks, partial(_drain_queue, ticks), _no_hint)


# ------------------------------------------------------------------------------------------------- dask


def _worker_version() -> str:
    """Run on every Dask worker at the start of a session: the motlee_graph it would run the jobs with."""
    from .. import __version__

    return __version__


@dataclass(frozen=True)
class _DaskTicks:
    """A job's progress on a Dask worker: each count becomes an event of ``topic``, which the scheduler passes
    on to the client that subscribed to it."""

    topic: str

    def __call__(self, frames: int) -> None:
        from distributed import get_worker

        get_worker().log_event(self.topic, int(frames))


def _take_event(events: queue.SimpleQueue, event) -> None:
    """A progress event ``(stamp, frames)`` from the scheduler: only a frame count moves the bar (anything else
    on the topic is not ours to trust, and must not break the run)."""
    frames = event[1] if isinstance(event, tuple | list) and len(event) == 2 else None
    if isinstance(frames, int) and not isinstance(frames, bool) and frames > 0:
        events.put(frames)


def _drain_events(events: queue.SimpleQueue) -> int:
    total = 0
    while not events.empty():
        total += events.get_nowait()
    return total


def _dask_hint(error: BaseException) -> str:
    if type(error).__name__ == "KilledWorker":  # by name: distributed is imported only where it is used
        return " (each worker that ran it died, e.g. killed or out of memory)"
    return ""


class DaskEngine(Engine):
    """The workers of the Dask distributed scheduler at ``scheduler`` (e.g. ``tcp://10.0.0.1:8786``).

    Each session connects a client (``timeout`` [s] to reach the scheduler; None: Dask's configured
    ``distributed.comm.timeouts.connect``), checks that every connected worker runs this motlee_graph version,
    submits the jobs as impure tasks (so that equal jobs are all run) and closes the client at the end. Progress
    comes back as events of a topic named for the session. Workers should each run one task at a time
    (``--nthreads 1``): a replay holds the GIL, so threads of one worker would only take turns.
    """

    name = "dask"
    remote = True

    def __init__(self, scheduler: str, *, timeout: float | None = None):
        from ..extras import require

        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ValueError(f"the dask engine needs a scheduler address such as tcp://HOST:8786, got {scheduler!r}")
        require("distributed", "dask", "the dask engine")  # fail here, before a run writes anything
        self.scheduler = scheduler.strip()
        self.timeout = timeout

    def describe(self) -> str:
        return f"dask ({self.scheduler})"

    def _connect(self):
        import distributed

        timeout = {} if self.timeout is None else {"timeout": self.timeout}  # None is not Dask's "default"
        try:
            return distributed.Client(self.scheduler, set_as_default=False, **timeout)
        except (OSError, TimeoutError, ValueError) as error:  # refused, timed out, or not an address
            raise EngineError(f"dask engine: cannot connect to the scheduler at {self.scheduler}: {error}") from error

    def _check_workers(self, client) -> None:
        from .. import __version__

        try:
            versions = client.run(_worker_version)
        except Exception as error:  # a worker that cannot import motlee_graph fails to unpickle the function
            raise EngineError(
                f"dask engine: a worker of the scheduler at {self.scheduler} cannot run motlee_graph"
                f" ({type(error).__name__}: {error}); install motlee_graph {__version__} on every worker"
            ) from error
        other = sorted(f"{worker} has {version}" for worker, version in versions.items() if version != __version__)
        if other:
            raise EngineError(
                f"dask engine: workers of the scheduler at {self.scheduler} run another motlee_graph than this"
                f" one ({__version__}): {', '.join(other)}"
            )

    @contextmanager
    def session(self, workers: int, progress: bool) -> Iterator[Session]:
        client = self._connect()
        try:
            self._check_workers(client)
            events: queue.SimpleQueue = queue.SimpleQueue()
            topic = f"motlee-graph-progress-{uuid.uuid4().hex}"
            if progress:  # the handler runs on the client's event-loop thread; the runner drains on its own
                client.subscribe_topic(topic, partial(_take_event, events))
            executor = client.get_executor(pure=False)
            yield Session(executor, _DaskTicks(topic) if progress else None, partial(_drain_events, events), _dask_hint)
        finally:
            client.close()


# ----------------------------------------------------------------------------------------------- choice

ENGINES = ("local", "dask")
"""The engines :func:`make_engine` knows (and the CLI's ``--engine`` offers)."""


def make_engine(name: str, address: str | None = None) -> Engine | None:
    """The engine ``name`` (one of :data:`ENGINES`) at ``address``: None (the runner's default, a local pool or
    a serial run) for ``local``, which takes no address; :class:`DaskEngine` for ``dask``, which needs one.

    Raises:
        ValueError: an unknown engine, or an address given to ``local`` or missing for ``dask``.
        MissingExtra: the engine's package is not installed.
    """
    if name == "local":
        if address is not None:
            raise ValueError(f"the local engine takes no address (got {address!r}); it runs on this machine")
        return None
    if name == "dask":
        if address is None:
            raise ValueError("the dask engine needs the scheduler's address (--scheduler tcp://HOST:8786)")
        return DaskEngine(address)
    raise ValueError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")
