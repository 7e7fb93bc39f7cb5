"""``motlee-graph benchmark`` end to end on a tiny matrix (2 families x 1 seed x 2 methods, 6 s logs): the JSON
table's structure, and its numbers against ``motlee-graph evaluate`` on the same outputs; then the same matrix
from its own logs with ``--logs``; and the library's input checks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from motlee_graph.cli import main
from motlee_graph.experiments.benchmark import (
    PAIRED_METRICS,
    TABLE_METRICS,
    BenchmarkLog,
    logs_from_directory,
    run_benchmark,
)

FAMILIES = ("mobile", "static/sigma_t=1")
METHODS = ("graph", "arun")

# RunMetrics field -> where `motlee-graph evaluate --json` has it
EVALUATE_FIELDS = {
    "mota": ("tracking", "team", "mota"),
    "idf1": ("tracking", "team", "idf1"),
    "switches": ("tracking", "team", "switches"),
    "false_positives": ("tracking", "team", "false_positives"),
    "misses": ("tracking", "team", "misses"),
    "translation_median": ("alignment", "pooled", "translation_median"),
    "heading_median_deg": ("alignment", "pooled", "heading_median_deg"),
    "nees_mean": ("alignment", "pooled", "nees_mean"),
    "nees_fraction_under_bound": ("alignment", "pooled", "nees_fraction_under_bound"),
}


def _cli_json(capsys, argv: list[str]) -> dict:
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark")
    argv = ["benchmark", "--families", ",".join(FAMILIES), "--seeds", "1", "--duration", "6"]
    argv += ["--methods", ",".join(METHODS), "--jobs", "1", "--quiet", "--json", "--output-dir", str(out)]
    assert main(argv) == 0
    return out


def test_writes_the_tables_plot_and_settings(tiny):
    for name in ("benchmark.md", "benchmark.json", "benchmark.png", "benchmark.config.yaml"):
        assert (tiny / name).stat().st_size > 100, name
    assert not list(tiny.rglob("*.partial*"))
    markdown = (tiny / "benchmark.md").read_text()
    assert "## Per family: means over the logs" in markdown and "## Against arun, log by log" in markdown
    assert "groundtruth" not in markdown  # not run, so no table against it
    import yaml

    settings = yaml.safe_load((tiny / "benchmark.config.yaml").read_text())
    assert settings["benchmark"]["families"] == list(FAMILIES) and settings["benchmark"]["seeds"] == 1
    assert settings["benchmark"]["duration"] == 6.0 and settings["benchmark"]["logs_simulated"] == 2
    assert "tracker" in settings["replay_config"]
    assert [log["family"] for log in settings["logs"]] == list(FAMILIES)
    assert all(log["seed"] == 0 and log["params"] for log in settings["logs"])


def test_json_structure(tiny):
    data = json.loads((tiny / "benchmark.json").read_text())
    assert data["methods"] == list(METHODS) and data["references"] == ["arun"]
    assert data["families"] == list(FAMILIES)
    assert [(m["family"], m["method"]) for m in data["family_means"]] == [(f, m) for f in FAMILIES for m in METHODS]
    assert all(set(m["mean"]) == set(TABLE_METRICS) and m["logs"] == 1 for m in data["family_means"])
    assert [(p["family"], p["method"], p["reference"], p["metric"]) for p in data["paired"]] == [
        (f, "graph", "arun", metric) for f in FAMILIES for metric in PAIRED_METRICS
    ]
    assert len(data["runs"]) == 4
    for run in data["runs"]:
        assert Path(run["output"]).exists() and Path(run["log"]).exists() and run["seed"] == 0
        assert Path(run["log"]).parent.relative_to(tiny / "logs").as_posix() == run["family"]


def test_numbers_equal_evaluate_on_the_same_outputs(tiny, capsys):
    data = json.loads((tiny / "benchmark.json").read_text())
    runs = {(r["family"], r["method"]): r for r in data["runs"]}
    for run in data["runs"]:
        scored = _cli_json(capsys, ["evaluate", run["log"], run["output"], "--json", "--no-series"])
        for name, (section, part, key) in EVALUATE_FIELDS.items():
            assert run["metrics"][name] == scored[section][part][key], (run["family"], run["method"], name)
    # One log per family: the family's mean is that run's value; the paired difference is graph minus arun.
    for mean in data["family_means"]:
        for name in TABLE_METRICS:
            assert mean["mean"][name] == runs[(mean["family"], mean["method"])]["metrics"][name]
    for pair in data["paired"]:
        graph = runs[(pair["family"], "graph")]["metrics"][pair["metric"]]
        arun = runs[(pair["family"], "arun")]["metrics"][pair["metric"]]
        if graph is None or arun is None:
            assert pair["differences"] == [] and pair["undefined"] == 1
        else:
            assert pair["differences"] == [pytest.approx(graph - arun, abs=1e-12)]
            assert pair["interval"] == [None, None]  # one log: no interval
    mota = {(m["family"], m["method"]): m["mean"]["mota"] for m in data["family_means"]}
    assert all(value <= 1.0 for value in mota.values()), mota
    assert mota[("mobile", "graph")] > 0.5 and mota[("mobile", "arun")] > 0.5, mota  # a known start


def test_logs_option_runs_the_same_matrix_on_given_logs(tiny, tmp_path, capsys):
    argv = ["benchmark", "--logs", str(tiny / "logs"), "--methods", "arun", "--jobs", "1", "--quiet", "--json"]
    again = _cli_json(capsys, [*argv, "--output-dir", str(tmp_path)])
    first = json.loads((tiny / "benchmark.json").read_text())
    assert again["families"] == list(FAMILIES) and again["paired"] == []
    before = {r["log"]: r["metrics"] for r in first["runs"] if r["method"] == "arun"}
    for run in again["runs"]:
        metrics = {k: v for k, v in run["metrics"].items() if k != "wall_time"}
        assert metrics == {k: v for k, v in before[run["log"]].items() if k != "wall_time"}
    assert main([*argv[:-1], "--seeds", "2", "--output-dir", str(tmp_path)]) == 2


def test_bad_inputs_are_named(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match=r"no \*.mcap file under"):
        logs_from_directory(tmp_path)
    with pytest.raises(ValueError, match="no logs given"):
        run_benchmark([])
    log = BenchmarkLog("mobile", tmp_path / "a.mcap", 0)
    with pytest.raises(ValueError, match="given twice"):
        run_benchmark([log, log])
    with pytest.raises(ValueError, match="methods must be given once"):
        run_benchmark([log], ["graph", "graph"])
    with pytest.raises(ValueError, match="not finite"):
        BenchmarkLog("mobile", "a.mcap", 0, {"x": math.nan})
    assert main(["benchmark", "--families", "nope", "--output-dir", str(tmp_path), "--quiet"]) == 1
    assert "unknown scenario family 'nope'" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("tracker: {nope: 1}\n")
    assert main(["benchmark", "--config", str(bad), "--output-dir", str(tmp_path / "b"), "--quiet"]) == 1
    assert "nope" in capsys.readouterr().err and not (tmp_path / "b").exists()  # nothing simulated
    assert main(["benchmark", "--engine", "dask", "--output-dir", str(tmp_path / "c"), "--quiet"]) == 2
    assert "--engine dask needs --scheduler" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_the_benchmark_runs_through_the_engine_it_is_given(tiny, tmp_path, monkeypatch, capsys):
    """--engine reaches the runner (the Dask engine itself is tested in test_sweep_engines.py)."""
    from motlee_graph.cli import common
    from motlee_graph.experiments import benchmark

    seen = []
    monkeypatch.setattr(common, "engine_from_args", lambda args: seen.append(args.engine) or None)
    real_sweep = benchmark.sweep

    def sweep(specs, **options):
        seen.append(options.get("engine", "absent"))
        return real_sweep(specs, **options)

    monkeypatch.setattr(benchmark, "sweep", sweep)
    logs = Path(tiny) / "logs"
    code = main(["benchmark", "--logs", str(logs), "--methods", "none", "--output-dir", str(tmp_path / "e"), "--quiet"])
    assert code == 0 and seen[0] == "local" and seen[1] is None
