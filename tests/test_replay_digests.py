"""Refactoring guard: every method replays the bundled logs into the output messages of the reference version
(the file's ``reference`` says which), with constraints.txt's packages, on any machine.

Exact bytes are not portable: OpenBLAS and numpy pick their kernels by CPU (``DYNAMIC_ARCH``, SIMD dispatch),
so the same code gives outputs that differ in the last bits of a float from one processor to the next. So the
fingerprint of an output (:func:`output_digest`) has two parts:

* ``sha256``: exact, over everything but the floats' values: every message's topic and log time, and its JSON
  payload with each float replaced by a placeholder (ids, counts, names, which tracks exist, how many
  messages). A changed decision changes it.
* ``sums``: the other floats' values, per block of ``BLOCK`` messages in file order and per key path (e.g.
  ``tracks.tracks.covariance``), as the sum of their magnitudes; :func:`same_outputs` accepts a difference up to
  ``RTOL`` times the sum plus ``ATOL`` (stamps, copied from the input, stay in the exact part). Measured on
  ``mobile.mcap`` with ``graph``, replayed once as the machine chose and once with another OpenBLAS kernel and
  numpy without AVX2/FMA (``OPENBLAS_CORETYPE=Prescott``, ``NPY_DISABLE_CPU_FEATURES``): the exact part was
  equal, the sums differed by at most 6e-9 of their value over the first 60 s and 2e-6 over the whole log (the
  alignment's marginal covariances), so ``RTOL`` leaves a margin of 50. A change of values shows where it
  moves the sum of its block and key path by more than ``RTOL`` of it: 1e-4 of every value, or metres in one
  position among a block's thousands. So this guards decisions and systematic changes, not a last digit.

``replay_digests.json`` holds them per log and method for the whole log (``digests``) and for its first
``PREFIX_SECONDS`` (``prefix_digests``: a replay is causal, so the excerpt's outputs are the prefix of the whole
log's). The suite replays the prefixes (every method, both logs, about a minute); ``make digests`` (run by CI)
replays the whole logs: ``MOTLEE_FULL_DIGESTS=1 pytest tests/test_replay_digests.py``. A change that is meant
to change the outputs must say so and regenerate the file: ``.venv/bin/python tests/test_replay_digests.py
--write``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
DIGESTS = Path(__file__).resolve().parent / "data" / "replay_digests.json"
LOGS = ("mobile", "static")
PREFIX_SECONDS = 60.0
FULL = os.environ.get("MOTLEE_FULL_DIGESTS") == "1"


BLOCK = 1000
RTOL = 1e-4
ATOL = 1e-6
"""A block's sum may differ by ``RTOL`` times its value plus ``ATOL`` (metres, radians, seconds, ...)."""
EXACT_KEYS = ("stamp",)
"""Floats kept exact, in the skeleton: stamps are copied from the input log, never computed."""


def _without_floats(value, path: str, floats: dict[str, list[float]]):
    """``value`` (parsed JSON) with every float but the ``EXACT_KEYS``' moved to ``floats`` under its key path
    (list indices left out) and replaced by None."""
    if isinstance(value, float):
        floats.setdefault(path, []).append(value)
        return None
    if isinstance(value, dict):
        return {
            key: item if key in EXACT_KEYS else _without_floats(item, f"{path}.{key}", floats)
            for key, item in value.items()
        }
    if isinstance(value, list):
        return [_without_floats(item, path, floats) for item in value]
    return value


def output_digest(path: str | Path) -> dict:
    """The fingerprint of an output (module docstring): message count, the exact SHA-256 of its messages
    without the floats' values (topic, log time, payload), and per block of messages and per key path the sum
    of the floats' magnitudes."""
    digest = hashlib.sha256()
    count = 0
    sums: list[dict[str, float]] = []
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            floats: dict[str, list[float]] = {}
            skeleton = _without_floats(json.loads(message.data), channel.topic.split("/")[-1], floats)
            digest.update(channel.topic.encode() + b"\0" + str(message.log_time).encode() + b"\0")
            digest.update(json.dumps(skeleton, sort_keys=True).encode() + b"\0")
            if count % BLOCK == 0:
                sums.append({})
            for key, values in floats.items():
                sums[-1][key] = sums[-1].get(key, 0.0) + math.fsum(abs(f) for f in values)
            count += 1
    return {"messages": count, "sha256": digest.hexdigest(), "sums": sums}


def _relative_differences(got: dict, expected: dict) -> list[tuple[float, int, str]]:
    """(difference over its tolerance ``RTOL |b| + ATOL``, block, key path) of every sum that differs, or None
    where the blocks or keys differ."""
    if len(got["sums"]) != len(expected["sums"]):
        return None
    out = []
    for block, (a, b) in enumerate(zip(got["sums"], expected["sums"], strict=True)):
        if set(a) != set(b):
            return None
        out.extend((abs(a[k] - b[k]) / (RTOL * abs(b[k]) + ATOL), block, k) for k in b if a[k] != b[k])
    return out


def same_outputs(got: dict, expected: dict) -> bool:
    """Whether two fingerprints are of the same outputs: equal counts and exact parts, sums within ``RTOL``."""
    if (got["messages"], got["sha256"]) != (expected["messages"], expected["sha256"]):
        return False
    differences = _relative_differences(got, expected)
    return differences is not None and all(d <= 1.0 for d, _, _ in differences)


def _replay_digest(job: tuple[str, str, bool]) -> dict:
    from motlee_graph.replay import replay
    from motlee_graph.runtime.excerpt import write_excerpt

    log, method, full = job
    with tempfile.TemporaryDirectory() as scratch:
        source = ROOT / "data" / f"{log}.mcap"
        if not full:
            source = write_excerpt(source, Path(scratch) / "prefix.mcap", PREFIX_SECONDS)
        out = Path(scratch) / "out.mcap"
        replay(source, method, out)
        return output_digest(out)


def _jobs(full: bool) -> list[tuple[str, str, bool]]:
    from motlee_graph.alignment import METHODS

    return [(log, method, full) for log in LOGS for method in METHODS]


@pytest.fixture(scope="module")
def replayed() -> dict[tuple[str, str], dict]:
    jobs = _jobs(FULL)
    with ProcessPoolExecutor(2) as pool:
        return {(log, method): d for (log, method, _), d in zip(jobs, pool.map(_replay_digest, jobs), strict=True)}


@pytest.mark.slow
@pytest.mark.parametrize("log", LOGS)
def test_every_method_replays_to_the_reference_outputs(replayed, log):
    expected = json.loads(DIGESTS.read_text())["digests" if FULL else "prefix_digests"][log]
    got = {method: digest for (name, method), digest in replayed.items() if name == log}
    assert set(got) == set(expected), "a method was added or removed: regenerate the digests"
    different = {m: _difference(got[m], expected[m]) for m in got if not same_outputs(got[m], expected[m])}
    assert not different, f"{log}: outputs differ from the reference for {sorted(different)}: {different}"


def _difference(got: dict, expected: dict) -> str:
    if (got["messages"], got["sha256"]) != (expected["messages"], expected["sha256"]):
        return f"messages {got['messages']} (reference {expected['messages']}), or their ids, names or counts"
    differences = _relative_differences(got, expected)
    if differences is None:
        return "the floats' blocks or key paths"
    worst, block, key = max(differences)
    return f"float values: {worst:.2e} times the tolerance in {key!r}, messages {block * BLOCK}-"


def _odometry_log(tmp_path, name: str, shift: float) -> Path:
    from motlee_graph.io import read_log
    from motlee_graph.io.writer import LogWriter

    data = read_log(ROOT / "data" / "static.mcap", groundtruth=False)
    path = tmp_path / f"{name}.mcap"
    with LogWriter(path) as writer:
        writer.write(data.scenario)
        for frame in data.frames[:3]:
            for odometry in frame.odometry.values():
                pose = type(odometry.pose)(odometry.pose.x + shift, odometry.pose.y, odometry.pose.theta)
                writer.write(type(odometry)(odometry.robot, odometry.stamp, pose, odometry.covariance))
    return path


def test_fingerprint_sees_a_changed_value_but_not_rounding(tmp_path):
    """A pose moved by 1e-4 m in every message is another output; moved by 1e-12 m (a machine's rounding) the
    same; the exact part alone is blind to values, the sums alone to structure."""
    base, moved, rounded = (
        output_digest(_odometry_log(tmp_path, name, shift))
        for name, shift in (("base", 0.0), ("moved", 1e-4), ("rounded", 1e-12))
    )
    assert base["messages"] == moved["messages"] and base["sha256"] == moved["sha256"]
    assert not same_outputs(moved, base)
    assert same_outputs(rounded, base) and rounded["sums"] != base["sums"]
    fewer = dict(base, messages=base["messages"] - 1)
    assert not same_outputs(fewer, base)


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    data = json.loads(DIGESTS.read_text())
    for key, full in (("digests", True), ("prefix_digests", False)):
        jobs = _jobs(full)
        with ProcessPoolExecutor(2) as pool:
            results = dict(zip(jobs, pool.map(_replay_digest, jobs), strict=True))
        data[key] = {log: {m: d for (name, m, _), d in results.items() if name == log} for log in LOGS}
    data["reference"] = "written by tests/test_replay_digests.py --write"
    DIGESTS.write_text(json.dumps(data, indent=1) + "\n")
