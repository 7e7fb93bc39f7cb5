"""A feature whose optional dependency is missing names the extra that installs it (exit 1, one line), and
writes nothing that looks like an output."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from motlee_graph.cli import main

STATIC = Path(__file__).resolve().parent.parent / "data" / "static.mcap"


def _hide(monkeypatch, module: str) -> None:
    for name in list(sys.modules):
        if name == module or name.startswith(module + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)  # `import module` now raises ImportError


def test_launch_without_zenoh_names_the_extra(monkeypatch, tmp_path, capsys):
    _hide(monkeypatch, "zenoh")
    code = main(["launch", str(STATIC), "--output", str(tmp_path / "team.mcap")])
    err = capsys.readouterr().err
    assert code == 1
    assert "needs zenoh: pip install 'motlee_graph[zenoh]'" in err
    assert len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_foxglove_export_without_sdk_names_the_extra(monkeypatch, tmp_path, capsys):
    from motlee_graph.visualization.foxglove_export import FoxgloveExporter

    _hide(monkeypatch, "foxglove")
    with pytest.raises(ImportError, match=r"Foxglove export .* pip install 'motlee_graph\[viz\]'"):
        FoxgloveExporter(STATIC, tmp_path / "viz.mcap")
    assert not (tmp_path / "viz.mcap").exists()


def test_replay_with_foxglove_but_no_sdk_leaves_no_output(monkeypatch, tmp_path, capsys):
    _hide(monkeypatch, "foxglove")
    out = tmp_path / "out.mcap"
    code = main(["replay", str(STATIC), "--output", str(out), "--foxglove", str(tmp_path / "viz.mcap"), "--quiet"])
    assert code == 1
    assert "pip install 'motlee_graph[viz]'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_compare_on_dask_without_distributed_names_the_extra(monkeypatch, tmp_path, capsys):
    _hide(monkeypatch, "distributed")
    out = tmp_path / "runs"
    code = main(
        ["compare", str(STATIC), "--engine", "dask", "--scheduler", "tcp://127.0.0.1:8786", "--output-dir", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 1
    assert "the dask engine needs distributed: pip install 'motlee_graph[dask]'" in err
    assert len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())
