"""Property-based tests (hypothesis) of what reads files: whatever a file holds, the log reader raises only
:class:`~motlee_graph.io.LogFormatError` and the config loader only
:class:`~motlee_graph.config.ConfigError` (both ValueErrors, which the CLI prints as one line).

The examples are derandomized (the same every run) and few, so that the suite stays fast; raise
``FUZZ_EXAMPLES`` to search harder: ``FUZZ_EXAMPLES=5000 pytest tests/test_fuzz_files.py``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import typing
from pathlib import Path

import pytest
import yaml
from conftest import BASE_STAMP, build_raw_log
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from motlee_graph.config import Config, ConfigError, from_mapping, load_config
from motlee_graph.io import LogFormatError, LogReader, LogWriter, decode, read_log, read_run_metadata

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "0")) or None


def fuzz(examples: int):
    """Hypothesis settings of these tests: ``examples`` examples (or FUZZ_EXAMPLES), reproducible."""
    return settings(
        max_examples=EXAMPLES or examples,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


SCRATCH = Path(tempfile.mkdtemp(prefix="motlee-fuzz-"))


@pytest.fixture(scope="module", autouse=True)
def scratch():
    yield SCRATCH
    for path in SCRATCH.iterdir():
        path.unlink()
    SCRATCH.rmdir()


def _valid_log_bytes(compression: str) -> bytes:
    """A tiny valid log (3 frames, 3 robots, outputs too) written with ``compression``."""
    raw = build_raw_log(SCRATCH, frames=3, outputs=True).write("seed-raw.mcap")
    reader = LogReader(raw)
    target = SCRATCH / f"seed-{compression}.mcap"
    with LogWriter(target, compression=compression) as writer:
        writer.write(reader.scenario)
        for message in reader:
            writer.write(message)
    data = target.read_bytes()
    raw.unlink()
    target.unlink()
    return data


SEEDS = {compression: _valid_log_bytes(compression) for compression in ("none", "zstd")}


def _read_everything(path: Path) -> None:
    """Read ``path`` every way the project does; only the documented errors may come out."""
    for lenient in (False, True):
        try:
            read_log(path, lenient=lenient)
        except LogFormatError:
            pass
    try:
        read_log(path, groundtruth=False, topics=["/alpha/odometry"])
    except LogFormatError:
        pass
    try:
        read_run_metadata(path)
    except ValueError:
        pass


# ---------------------------------------------------------------------------------------------- MCAP bytes

_EDIT = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 2**32), st.integers(1, 255)),
    st.tuples(st.just("set"), st.integers(0, 2**32), st.integers(0, 255)),
    st.tuples(st.just("cut"), st.integers(0, 2**32), st.integers(1, 64)),
    st.tuples(st.just("insert"), st.integers(0, 2**32), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("truncate"), st.integers(0, 2**32), st.just(0)),
)


def _mutate(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for kind, where, what in edits:
        if not out:
            break
        at = where % len(out)
        if kind == "flip":
            out[at] ^= what
        elif kind == "set":
            out[at] = what
        elif kind == "cut":
            del out[at : at + what]
        elif kind == "insert":
            out[at:at] = what
        else:
            del out[at:]
    return bytes(out)


@fuzz(150)
@given(compression=st.sampled_from(sorted(SEEDS)), edits=st.lists(_EDIT, min_size=1, max_size=4))
@example(compression="none", edits=[("flip", 89, 1)])  # a chunk's data length: gigabytes (MemoryError once)
@example(compression="none", edits=[("truncate", 8, 0)])  # shorter than a footer (OSError from a seek once)
def test_a_mutated_mcap_raises_only_log_format_errors(compression, edits):
    path = SCRATCH / "mutated.mcap"
    path.write_bytes(_mutate(SEEDS[compression], edits))
    _read_everything(path)


# ---------------------------------------------------------------------------------------------- JSON messages

_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=12,
)
"""Any JSON value, NaN and infinity included (Python's json writes them)."""

_VALID = {record.topic: record.data for record in reversed(build_raw_log(SCRATCH, frames=1, outputs=True).records)}
_SCENARIO = decode("/scenario", _VALID["/scenario"])


def _paths(value, prefix=()):
    """Every path into a JSON value (tuples of keys and indices), the root first."""
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _paths(item, (*prefix, index))


def _replace(value, path, new, delete: bool):
    if not path:
        return new
    copy = json.loads(json.dumps(value))
    parent = copy
    for part in path[:-1]:
        parent = parent[part]
    if delete:
        del parent[path[-1]]
    else:
        parent[path[-1]] = new
    return copy


@st.composite
def mutated_message(draw):
    """A valid message of some topic with one to three subtrees replaced by (or deleted for) random JSON."""
    topic = draw(st.sampled_from(sorted(_VALID)))
    data = _VALID[topic]
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        path = draw(st.sampled_from(paths))
        delete = bool(path) and draw(st.booleans())
        data = _replace(data, path, draw(_JSON), delete)
    return topic, data


@fuzz(200)
@given(mutated_message())
def test_decoding_a_mutated_message_raises_only_log_format_errors(message):
    topic, data = message
    try:
        decode(topic, data, None if topic == "/scenario" else _SCENARIO, log_time=round(BASE_STAMP * 1e9))
    except LogFormatError as error:
        assert str(error).startswith(topic)


@fuzz(60)
@given(mutated_message(), st.sampled_from(["plain", "bytes", "deep"]))
def test_reading_a_log_with_a_mutated_message_raises_only_log_format_errors(message, form):
    """The same through the whole reader, with the payload also as raw bytes or buried deep in JSON."""
    topic, data = message
    log = build_raw_log(SCRATCH, frames=2, outputs=True)
    record = log.find(topic)
    if form == "plain":
        record.data = data
    elif form == "bytes":
        record.data = json.dumps(data).encode()[: max(1, len(json.dumps(data)) // 2)]
    else:  # a JSON value nested deeper than Python's recursion limit, beside the message's fields
        text = json.dumps(data).encode()
        record.data = b'{"deep": ' + b"[" * 3000 + b"]" * 3000 + (b", " + text[1:] if text[:1] == b"{" else b"}")
    _read_everything(log.write("mutated-message.mcap"))


# ---------------------------------------------------------------------------------------------- config


def _value_for(annotation, depth: int):
    """Values of roughly the right kind for a config field, often out of range or of the wrong type."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    junk = _JSON
    if dataclasses.is_dataclass(annotation):
        return _mapping_for(annotation, depth + 1) | junk if depth < 4 else junk
    if annotation is float:
        return st.floats(allow_nan=True, allow_infinity=True) | st.integers(-(10**400), 10**400) | junk
    if annotation is int:
        return st.integers(-(10**400), 10**400) | st.floats() | junk
    if origin is typing.Literal:
        return st.sampled_from(args) | junk
    if origin in (tuple, list):
        item = _value_for(args[0], depth + 1) if args else junk
        return st.lists(item, max_size=3) | junk
    return junk


def _mapping_for(cls, depth: int = 0):
    hints = typing.get_type_hints(cls)
    fields = {f.name: _value_for(hints[f.name], depth) for f in dataclasses.fields(cls) if f.init}
    unknown = st.dictionaries(st.text(max_size=6) | st.integers(), _JSON, max_size=2)
    return st.builds(lambda known, extra: {**extra, **known}, st.fixed_dictionaries({}, optional=fields), unknown)


@fuzz(150)
@given(_mapping_for(Config))
def test_a_random_config_mapping_raises_only_config_errors(mapping):
    try:
        config = from_mapping(Config, mapping)
    except ConfigError:
        return
    # whatever is accepted is finite and bounded
    for value in _numbers(dataclasses.asdict(config)):
        assert math.isfinite(value) and abs(value) <= 1e12


def _numbers(value):
    if isinstance(value, dict):
        for item in value.values():
            yield from _numbers(item)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _numbers(item)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        yield value


def _load(text: str) -> None:
    """load_config of a file holding ``text``: a Config, or a one-line ConfigError naming the file."""
    path = SCRATCH / "config.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        load_config(path)
    except ConfigError as error:
        assert "\n" not in str(error) and str(path) in str(error)


@fuzz(100)
@given(
    st.one_of(
        _mapping_for(Config).map(lambda m: yaml.safe_dump(m, allow_unicode=True)),
        st.text(max_size=200),
        st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
        st.integers(1, 40).map(lambda n: "a:\n" + "".join(" " * k + "b:\n" for k in range(1, n))),
    )
)
def test_a_random_config_file_raises_only_config_errors(text):
    _load(text)


def test_a_config_nested_too_deeply_is_a_config_error():
    # 600 nested lists exhaust PyYAML's recursion (a RecursionError before the fix); deeper ones only take longer
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_config(_write("[" * 600 + "]" * 600))


def _write(text: str) -> Path:
    path = SCRATCH / "deep.yaml"
    path.write_text(text)
    return path
