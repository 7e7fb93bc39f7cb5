"""Typed, validated configuration from YAML.

Config sections are frozen dataclasses. :func:`from_mapping` builds one from a (YAML) mapping, checking
every key and type, and names the offending key by its dotted path (``tracker.gate_probability``).
Each section validates its own ranges in ``__post_init__`` with :func:`require`.

Every number must be finite and at most :data:`MAX_MAGNITUDE` in absolute value (YAML's ``.inf`` and
``.nan`` are errors): the maths multiplies config values with one another and with log values, and this
bound keeps every such product far from overflowing.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from ..outputs import write_text

__all__ = [
    "MAX_MAGNITUDE",
    "ConfigError",
    "dump_yaml",
    "from_mapping",
    "load_yaml",
    "replace_path",
    "require",
    "to_mapping",
]

T = TypeVar("T")

MAX_MAGNITUDE = 1e12
"""The largest absolute value of a config number (and of a log number, :mod:`motlee_graph.io.codec`): a
product of 25 such values is still below 1e300, so no covariance, gain or distance the maths forms from them
overflows a float."""


class ConfigError(ValueError):
    """A configuration value that is missing, unknown, of the wrong type or out of range."""


def require(condition: bool, key: str, message: str) -> None:
    """Raise :class:`ConfigError` for ``key`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(f"config key '{key}': {message}")


def _convert(value: Any, annotation: Any, path: str) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _convert(value, option, path)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(f"config key '{path}': {value!r} matches none of {annotation}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"config key '{path}': {value!r} is not one of {list(args)}")
        return value
    if dataclasses.is_dataclass(annotation):
        if isinstance(value, annotation):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key '{path}': expected a mapping, got {type(value).__name__}")
        return from_mapping(annotation, value, path)
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"config key '{path}': expected a list, got {type(value).__name__}")
        item_type = args[0] if args else Any
        return tuple(_convert(v, item_type, f"{path}[{i}]") for i, v in enumerate(value))
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"config key '{path}': expected a number, got {value!r}")
        return float(_bounded(value, path))
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{path}': expected an integer, got {value!r}")
        return _bounded(value, path)
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{path}': expected true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{path}': expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config annotation {annotation!r} at {path}")


def _bounded(value: int | float, path: str) -> int | float:
    """``value`` if finite and within :data:`MAX_MAGNITUDE`, else :class:`ConfigError`."""
    if not -MAX_MAGNITUDE <= value <= MAX_MAGNITUDE:  # false for NaN too; exact for integers of any size
        raise ConfigError(f"config key '{path}': {value!r} is not a finite number within +-{MAX_MAGNITUDE:g}")
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any] | None, path: str = "") -> T:
    """Build the dataclass ``cls`` from ``data``; missing keys take their defaults."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(f"config key '{path or '<root>'}': expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    # YAML keys may be numbers, or strings with line breaks: named so that the error stays one line
    unknown = sorted(
        key if isinstance(key, str) and key.isprintable() else repr(key) for key in set(data) - set(fields)
    )
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(
            f"unknown config key(s) {', '.join(where + k for k in unknown)}; "
            f"known keys here: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name in fields:
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f"{path}.{name}" if path else name)
    try:
        return cls(**kwargs)
    except ConfigError as error:
        if path and "config key '" in str(error):
            raise ConfigError(str(error).replace("config key '", f"config key '{path}.", 1)) from None
        raise


def to_mapping(config: Any) -> Any:
    """Plain data (dicts, lists, scalars) of a config dataclass, for writing YAML."""
    if dataclasses.is_dataclass(config):
        return {f.name: to_mapping(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, tuple | list):
        return [to_mapping(v) for v in config]
    return config


def load_yaml(path: str | Path) -> Any:
    """The YAML document in ``path`` (``{}`` for an empty file).

    Raises:
        FileNotFoundError: no such file.
        ConfigError: a directory, not UTF-8, not YAML, or nested too deeply to read.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"config file not found: {path}")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a config file (FILE.yaml)")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML ({' '.join(str(error).split())})") from None
    except UnicodeDecodeError as error:
        raise ConfigError(f"{path}: not a UTF-8 text file ({error})") from None
    except RecursionError:
        raise ConfigError(f"{path}: YAML nested too deeply to read") from None
    return {} if data is None else data


def dump_yaml(config: Any, path: str | Path | None = None) -> str:
    """YAML text of a config dataclass; also written to ``path`` when given."""
    text = yaml.safe_dump(to_mapping(config), sort_keys=False, default_flow_style=None)
    if path is not None:
        write_text(path, text)  # whole or not at all
    return text


def replace_path(config: T, dotted: str, value: Any) -> T:
    """A copy of ``config`` with one nested field replaced, e.g. ``replace_path(c, "tracker.kappa", 30)``."""
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(config, **{head: value})
    return dataclasses.replace(config, **{head: replace_path(getattr(config, head), rest, value)})
