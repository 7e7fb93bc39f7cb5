"""benchmarks/replay_speed.py runs each version's own code: its subprocess imports motlee_graph from the checkout
it is given, never through the editable install, and says which file it imported."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("replay_speed", ROOT / "benchmarks" / "replay_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_job_imports_the_given_checkout_and_times_the_tracker(bench, tmp_path):
    job = {"kind": "tracker", "robots": 2, "people": 3, "frames": 24, "script": str(bench.TRACKER_SCRIPT)}
    result = bench.run_child(ROOT, job, tmp_path)
    assert result["module"] == str(ROOT / "motlee_graph" / "__init__.py")
    assert result["ms"] > 0 and result["process_cpu"] > 0


def test_a_checkout_without_the_package_is_not_shadowed_by_the_editable_install(bench, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    job = {"kind": "tracker", "robots": 2, "people": 3, "frames": 24, "script": str(bench.TRACKER_SCRIPT)}
    with pytest.raises(RuntimeError, match="No module named 'motlee_graph'"):
        bench.run_child(empty, job, tmp_path)
