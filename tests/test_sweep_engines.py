"""Sweeps on a distributed engine: the same comparison on a local Dask cluster (two worker processes on
loopback) gives the local pool's results, down to the output files' bytes; progress, worker errors, paths
and connection failures are reported as on the local pool."""

from __future__ import annotations

import json
import math
import socket
from pathlib import Path
from types import SimpleNamespace

import pytest

distributed = pytest.importorskip("distributed", reason="the dask engine needs the dask extra (make install)")
import dask  # noqa: E402
from conftest import build_raw_log  # noqa: E402

import motlee_graph  # noqa: E402
from motlee_graph.cli import main  # noqa: E402
from motlee_graph.config import load_config  # noqa: E402
from motlee_graph.experiments import DaskEngine, EngineError, RunFailed, RunSpec, compare, run_jobs  # noqa: E402
from motlee_graph.experiments.runner import run_job, run_pool  # noqa: E402

METHODS = ("graph", "none")
DURATION = 6.0  # [s] of simulated log: 60 frames, enough for both methods to align and track


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    from frontends.simulator import simulate

    directory = tmp_path_factory.mktemp("sweep")
    paths = []
    for seed in (0, 1):
        path = directory / f"mobile{seed}.mcap"
        simulate("mobile", seed, path, duration=DURATION, validate=False)
        paths.append(str(path))
    return paths


@pytest.fixture(scope="module")
def scheduler():
    """A local Dask cluster on loopback: two worker processes of one thread each, no dashboard."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def local(logs, tmp_path_factory):
    return compare(logs, METHODS, jobs=2, out_dir=tmp_path_factory.mktemp("local"))


@pytest.fixture(scope="module")
def remote(logs, scheduler, tmp_path_factory):
    return compare(logs, METHODS, engine=DaskEngine(scheduler), out_dir=tmp_path_factory.mktemp("dask"))


def _numbers(result) -> list:
    """Every run's metrics but the wall time, and its evaluation but the output path; NaN as None."""
    out = []
    for run in result.runs:
        metrics = {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in run.metrics.without_wall_time().items()
        }
        evaluation = run.evaluation.to_dict()
        evaluation.pop("output")
        out.append((run.index, run.label, run.log, run.method, metrics, json.dumps(evaluation, sort_keys=True)))
    return out


def _summaries(result) -> list:
    """The aggregates as strict JSON, without the wall times."""
    out = []
    for summary in result.to_dict()["summaries"]:
        for statistic in ("mean", "median"):
            summary[statistic].pop("wall_time")
        out.append(summary)
    return out


def test_dask_cluster_gives_the_local_pools_results(local, remote, logs, scheduler):
    assert [(r.log, r.method) for r in remote.runs] == [(log, m) for log in logs for m in METHODS]
    assert _numbers(remote) == _numbers(local)
    for a, b in zip(local.runs, remote.runs, strict=True):
        assert a.replay.frames == b.replay.frames == round(DURATION * 10)
        assert Path(a.output).read_bytes() == Path(b.output).read_bytes()  # the outputs, byte for byte
    assert _summaries(remote) == _summaries(local)
    # the report says where the runs ran: a cluster's parallelism is its workers', not a jobs count
    assert (local.jobs, local.engine) == (2, "local")
    assert (remote.jobs, remote.engine) == (None, f"dask ({scheduler})")
    assert remote.to_dict()["engine"] == f"dask ({scheduler})" and remote.to_dict()["jobs"] is None
    assert f"on dask ({scheduler})." in remote.format_table().splitlines()[0]
    assert "2 job(s)." in local.format_table().splitlines()[0]


class _Bar:
    def __init__(self):
        self.n = 0

    def update(self, n=1):
        self.n += n


def test_progress_and_worker_scratch(logs, scheduler, local):
    """Frames reach the client as events; outputs that are not kept are scored in the worker's own scratch."""
    specs = [RunSpec(Path(log).stem, log, "none") for log in logs]
    configs = [load_config(None)] * len(specs)
    bar = _Bar()
    runs = run_pool(specs, configs, 1, "/nonexistent/not-used", False, bar, engine=DaskEngine(scheduler))
    assert bar.n == 2 * round(DURATION * 10)
    assert all(run.output is None for run in runs)
    serial = [run_job(i, spec, configs[i], None, False) for i, spec in enumerate(specs)]  # scratch here too
    assert _numbers(SimpleNamespace(runs=runs)) == _numbers(SimpleNamespace(runs=serial))


def test_a_worker_error_names_the_job(logs, scheduler, tmp_path):
    no_truth = build_raw_log(tmp_path, groundtruth=False).write("notruth.mcap")
    specs = [RunSpec("ok", logs[0], "none"), RunSpec("bad", str(no_truth), "none")]
    with pytest.raises(RunFailed, match=r"run 1 \(label 'bad', .*notruth\.mcap with none\) failed: ") as caught:
        run_jobs(specs, engine=DaskEngine(scheduler))
    with pytest.raises(RunFailed) as here:
        run_jobs(specs, jobs=1)
    assert str(caught.value) == str(here.value)  # the worker's own message, as a run in this process gives it
    assert type(caught.value.__cause__) is type(here.value.__cause__)


def test_relative_paths_are_refused_before_anything_is_written(logs, scheduler, tmp_path, monkeypatch):
    monkeypatch.chdir(Path(logs[0]).parent)
    engine = DaskEngine(scheduler)
    with pytest.raises(ValueError, match=r"run 0 \(label 'mobile0', mobile0\.mcap with none\).*absolute log path"):
        run_jobs([RunSpec("mobile0", Path(logs[0]).name, "none")], engine=engine)
    with pytest.raises(ValueError, match="absolute output directory"):
        run_jobs([RunSpec("mobile0", logs[0], "none")], engine=engine, out_dir="relative-out")
    assert not Path("relative-out").exists()
    with pytest.raises(ValueError, match="jobs=2 sets the local pool's processes"):
        run_jobs([RunSpec("mobile0", logs[0], "none")], engine=engine, jobs=2)


def test_cli_runs_on_the_cluster_with_absolute_paths(logs, scheduler, tmp_path, monkeypatch, capsys, local):
    monkeypatch.chdir(Path(logs[0]).parent)
    args = ["compare", "mobile0.mcap", "--methods", "none", "--engine", "dask", "--scheduler", scheduler]
    code = main([*args, "--json", "--quiet", "--output-dir", "runs"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert (data["engine"], data["jobs"], data["logs"]) == (f"dask ({scheduler})", None, [logs[0]])
    (run,) = data["runs"]
    assert run["output"] == str(Path(logs[0]).parent / "runs" / "0000-mobile0-none.mcap")
    assert Path(run["output"]).read_bytes() == Path(local.run(logs[0], "none").output).read_bytes()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--engine", "dask"], "--engine dask needs --scheduler ADDRESS"),
        (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler is a Dask scheduler's address: it needs --engine dask"),
        (["--engine", "dask", "--scheduler", "tcp://127.0.0.1:8786", "--jobs", "2"], "--jobs sets the local pool's"),
    ],
)
def test_cli_options_that_do_not_fit(logs, tmp_path, capsys, extra, message):
    code = main(["compare", logs[0], "--methods", "none", "--output-dir", str(tmp_path / "out"), *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_an_unreachable_scheduler_is_one_line(logs, tmp_path, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(EngineError, match=f"dask engine: cannot connect to the scheduler at {address}"):
        run_jobs([RunSpec("m", logs[0], "none")], engine=DaskEngine(address, timeout=1.0))
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):  # the CLI takes Dask's configured timeout
        code = main(["compare", logs[0], "--methods", "none", "--engine", "dask", "--scheduler", address, "-q"])
    err = capsys.readouterr().err
    assert code == 1 and f"cannot connect to the scheduler at {address}" in err


def test_workers_with_another_version_are_refused(logs, scheduler, monkeypatch):
    real = motlee_graph.__version__
    monkeypatch.setattr(motlee_graph, "__version__", "0.0.0+other")
    with pytest.raises(EngineError, match=rf"run another motlee_graph than this one \(0\.0\.0\+other\): .* has {real}"):
        run_jobs([RunSpec("m", logs[0], "none")], engine=DaskEngine(scheduler))


def test_a_dead_worker_gets_a_hint(logs):
    error = distributed.KilledWorker("run_job-1", SimpleNamespace(address="tcp://127.0.0.1:1"), 3)
    from motlee_graph.experiments.engines import _dask_hint

    message = str(RunFailed.of(2, RunSpec("x", logs[0], "none"), error, _dask_hint(error)))
    assert message.startswith("run 2 (label 'x'") and "all those workers died" in message
    assert message.endswith("(each worker that ran it died, e.g. killed or out of memory)")
    assert _dask_hint(ValueError("bad")) == ""


def test_a_scheduler_address_is_required():
    with pytest.raises(ValueError, match="needs a scheduler address"):
        DaskEngine("  ")


def test_progress_events_that_are_not_frame_counts_are_ignored():
    import queue

    from motlee_graph.experiments.engines import _drain_events, _take_event

    events = queue.SimpleQueue()
    for event in [(1.0, 25), (2.0, "25"), (3.0, -4), (4.0, True), (5.0, None), "junk", (6.0,), (7.0, 3)]:
        _take_event(events, event)
    assert _drain_events(events) == 28 and _drain_events(events) == 0
