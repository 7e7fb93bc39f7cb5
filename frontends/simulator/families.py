"""Scenario families: a preset whose parameters are drawn per seed from documented ranges.

A family (``families/<name>.yaml`` next to this module, or any YAML file of the same shape) says::

    name: clutter
    description: one line for the tables
    extends: mobile           # start from another family (its base, scenario and parameters, not its variants)
    base: mobile              # or from a preset (presets/<name>.yaml) or a scenario file; one of extends / base
    scenario: {...}           # optional: merged key by key over the base's scenario (lists are replaced)
    parameters:               # each drawn once per seed, uniformly in [low, high]
      sensor.person.detection_probability: [0.7, 0.9]           # sets that scenario key
      pedestrians.count: {range: [3, 6], integer: true}          # an integer in low..high, both included
      drift: {range: [3.0, 5.0], scales: {odometry.gyro_bias_sigma: 1, odometry.heading_var_per_rad: 2}}
    variants:                 # optional: sub-families, each a few fixed scenario keys
      sigma_t=0: {initial_alignment.error_t: 0.0}
      sigma_t=1: {initial_alignment.error_t: 1.0}

A file named in ``extends`` or ``base`` is relative to the family file's folder. A parameter with ``scales`` is a
factor ``f``: each listed key's base value is multiplied by ``f ** power``
(power 2 for a variance, so that its standard deviation scales by ``f``). A family that ``extends`` another
inherits its parameters; one of the same name replaces the inherited one.

Draws: parameter ``name`` of seed ``s`` is ``low + u (high - low)`` with ``u`` the first uniform of the
stream ``default_rng([s, STREAM_FAMILY, crc32(name)])`` (an integer parameter rounds ``low - 0.5 + u (high -
low + 1)`` to the nearest integer). Each parameter has its own stream, so for one seed every family and
variant that shares a parameter draws the same ``u``: ``clutter``, ``drift`` and ``unknown-start`` of seed
``s`` are the ``mobile`` world of seed ``s`` with one thing changed, and the variants of one seed differ only in
their fixed keys. The seed is also the scenario's seed (:func:`frontends.simulator.simulate`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from motlee_graph.config.loader import ConfigError, load_yaml, to_mapping

from .config import ScenarioConfig, preset_names, preset_path, scenario_from_mapping
from .world import STREAM_FAMILY

__all__ = [
    "DrawnScenario",
    "Family",
    "Parameter",
    "draw_scenario",
    "family_names",
    "family_path",
    "load_family",
]

_FAMILY_KEYS = {"name", "description", "extends", "base", "scenario", "parameters", "variants"}


@dataclass(frozen=True)
class Parameter:
    """One drawn parameter: ``low``..``high`` (integers with ``integer``); it sets the scenario key ``name``,
    or, with ``scales`` (key -> power), multiplies each of those keys' base values by ``value ** power``."""

    name: str
    low: float
    high: float
    integer: bool = False
    scales: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        where = f"parameters.{self.name}"
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ConfigError(f"config key '{where}': range must be [low, high] with low <= high, finite numbers")
        if self.integer and (self.low != round(self.low) or self.high != round(self.high)):
            raise ConfigError(f"config key '{where}': an integer parameter needs integer bounds")
        for key, power in self.scales.items():
            if not (isinstance(power, int | float) and math.isfinite(power)):
                raise ConfigError(f"config key '{where}.scales.{key}': the power must be a finite number")
        object.__setattr__(self, "scales", MappingProxyType(dict(self.scales)))

    def draw(self, seed: int) -> float | int:
        """This parameter's value for ``seed`` (see the module docstring)."""
        u = float(np.random.default_rng([int(seed), STREAM_FAMILY, zlib.crc32(self.name.encode())]).uniform())
        if self.integer:
            low, high = int(self.low), int(self.high)
            return min(high, max(low, round(low - 0.5 + u * (high - low + 1))))
        return self.low + u * (self.high - self.low)

    def describe(self) -> str:
        """The range as the docs show it, e.g. ``0.7-0.9`` or ``3-6 (integer)``."""
        text = f"{self.low:g}-{self.high:g}" + (" (integer)" if self.integer else "")
        if self.scales:
            keys = ", ".join(f"{k}" + (f"^{p:g}" if p != 1 else "") for k, p in self.scales.items())
            text += f" x ({keys})"
        return text


@dataclass(frozen=True)
class Family:
    """A loaded family: its base scenario (plain data), parameters and variants (name -> fixed keys)."""

    name: str
    description: str
    scenario: Mapping[str, Any] = field(repr=False)
    parameters: tuple[Parameter, ...]
    variants: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    source: str = ""

    @property
    def labels(self) -> tuple[str, ...]:
        """The family's sub-family labels: ``name`` alone, or ``name/variant`` for each variant."""
        return tuple(f"{self.name}/{v}" for v in self.variants) if self.variants else (self.name,)


@dataclass(frozen=True)
class DrawnScenario:
    """One seed of one (family, variant): the scenario to simulate and what was drawn for it.

    ``label`` is ``family`` or ``family/variant``; ``values`` the drawn parameters by name; ``mapping`` the
    scenario as plain data, as it would be written in a scenario file."""

    family: str
    variant: str | None
    seed: int
    values: Mapping[str, float]
    mapping: Mapping[str, Any] = field(repr=False)
    config: ScenarioConfig = field(repr=False)

    @property
    def label(self) -> str:
        return self.family if self.variant is None else f"{self.family}/{self.variant}"

    def digest(self, version: str) -> str:
        """12 hex digits of SHA-256 over (``version``, seed, the validated scenario with every default filled
        in): a cache key for the log it simulates."""
        scenario = to_mapping(self.config)
        text = json.dumps({"version": version, "seed": self.seed, "scenario": scenario}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def family_names() -> tuple[str, ...]:
    """Names of the built-in families (``families/<name>.yaml``)."""
    folder = resources.files(__package__).joinpath("families")
    return tuple(sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml")))


def family_path(name: str) -> Path:
    """Path of a built-in family's YAML file."""
    if name not in family_names():
        raise ConfigError(f"unknown scenario family {name!r}; families: {', '.join(family_names())}")
    return Path(str(resources.files(__package__).joinpath("families", f"{name}.yaml")))


def _merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _parameter(name: str, spec: Any, where: str) -> Parameter:
    if isinstance(spec, list | tuple):
        spec = {"range": spec}
    if not isinstance(spec, Mapping) or set(spec) - {"range", "integer", "scales"} or "range" not in spec:
        raise ConfigError(
            f"{where}: config key 'parameters.{name}': expected [low, high] or {{range: [low, high], integer, scales}}"
        )
    bounds = spec["range"]
    if not (isinstance(bounds, list | tuple) and len(bounds) == 2 and all(isinstance(b, int | float) for b in bounds)):
        raise ConfigError(f"{where}: config key 'parameters.{name}.range': expected [low, high], got {bounds!r}")
    scales = spec.get("scales") or {}
    if not isinstance(scales, Mapping):
        raise ConfigError(f"{where}: config key 'parameters.{name}.scales': expected a mapping key -> power")
    try:
        return Parameter(name, float(bounds[0]), float(bounds[1]), bool(spec.get("integer", False)), scales)
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None


def _beside(path: Path, name: str, builtin: tuple[str, ...]) -> str:
    """``name`` as given when it is built in or absolute, else relative to the folder of the file ``path``."""
    if name in builtin or Path(name).is_absolute():
        return name
    return str(path.parent / name)


def load_family(family: str | Path, _seen: tuple[str, ...] = ()) -> Family:
    """A family from a built-in name (:func:`family_names`) or a YAML file (see the module docstring).
    ``_seen``: the files of the families that extend this one (a loop is an error)."""
    path = family_path(str(family)) if str(family) in family_names() else Path(family)
    if not path.exists():
        raise FileNotFoundError(
            f"scenario family {str(family)!r} is neither built in ({', '.join(family_names())}) nor a file"
        )
    where = str(path)
    if str(path.resolve()) in _seen:
        raise ConfigError(f"{where}: config key 'extends': the family extends itself (through {len(_seen)} others)")
    data = load_yaml(path)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: a family is a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - _FAMILY_KEYS)
    if unknown:
        raise ConfigError(
            f"{where}: unknown family key(s) {', '.join(unknown)}; known: {', '.join(sorted(_FAMILY_KEYS))}"
        )
    name = data.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}: config key 'name': a family needs a name without '/', got {name!r}")
    if ("extends" in data) == ("base" in data):
        raise ConfigError(f"{where}: a family names exactly one of 'extends' (a family) or 'base' (a preset)")
    overrides = data.get("scenario") or {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{where}: config key 'scenario': expected a mapping")
    raw = data.get("parameters") or {}
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: config key 'parameters': expected a mapping name -> range")
    if "extends" in data:
        parent = load_family(_beside(path, str(data["extends"]), family_names()), (*_seen, str(path.resolve())))
        scenario = _merge(parent.scenario, overrides)
        parameters = {p.name: p for p in parent.parameters}
    else:
        base = _beside(path, str(data["base"]), preset_names())
        scenario = _merge(load_yaml(preset_path(base) if base in preset_names() else base), overrides)
        parameters = {}
    parameters.update({str(k): _parameter(str(k), v, where) for k, v in raw.items()})
    variants = data.get("variants") or {}
    if not isinstance(variants, Mapping) or not all(isinstance(v, Mapping) for v in variants.values()):
        raise ConfigError(f"{where}: config key 'variants': expected a mapping name -> {{scenario key: value}}")
    bad = [v for v in variants if not str(v) or "/" in str(v)]
    if bad:
        raise ConfigError(f"{where}: config key 'variants': names must be non-empty without '/', got {bad}")
    return Family(
        name=name,
        description=str(data.get("description", "")),
        scenario=scenario,
        parameters=tuple(parameters.values()),
        variants={str(k): dict(v) for k, v in variants.items()},
        source=where,
    )


def _lookup(mapping: Mapping[str, Any], dotted: str, where: str) -> Any:
    node: Any = mapping
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"{where}: scenario key {dotted!r} is not in the base scenario (nothing to scale)")
        node = node[part]
    return node


def _assign(mapping: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node = mapping
    for part in parents:
        child = node.get(part)
        node[part] = dict(child) if isinstance(child, Mapping) else {}
        node = node[part]
    node[last] = value


def draw_scenario(
    family: Family | str | Path, seed: int, variant: str | None = None, *, duration: float | None = None
) -> DrawnScenario:
    """The scenario of ``family`` (a :class:`Family`, a built-in name or a file) for ``seed``, in ``variant``
    (required when the family has variants): every parameter drawn (module docstring), then the variant's
    fixed keys, then ``duration`` [s] (when given), then validated as a
    :class:`~frontends.simulator.ScenarioConfig`.

    Raises:
        ConfigError: an unknown variant, a scaled key missing from the base, or an invalid drawn scenario (the
            message names the family, variant, seed and key).
    """
    family = family if isinstance(family, Family) else load_family(family)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if family.variants and variant not in family.variants:
        raise ConfigError(f"family {family.name!r} needs a variant: one of {', '.join(family.variants)}")
    if not family.variants and variant is not None:
        raise ConfigError(f"family {family.name!r} has no variants, got {variant!r}")
    where = f"family {family.name!r}" + (f" variant {variant!r}" if variant else "") + f" seed {seed}"
    mapping = copy.deepcopy(dict(family.scenario))
    values: dict[str, float] = {}
    for parameter in family.parameters:
        value = parameter.draw(int(seed))
        values[parameter.name] = value
        if not parameter.scales:
            _assign(mapping, parameter.name, value)
        for key, power in parameter.scales.items():
            _assign(mapping, key, float(_lookup(mapping, key, where)) * value**power)
    for key, value in (family.variants.get(variant) or {}).items():
        _assign(mapping, str(key), copy.deepcopy(value))
    if duration is not None:
        mapping["duration"] = float(duration)
    mapping["name"] = family.name if variant is None else f"{family.name}-{variant}"
    try:
        config = scenario_from_mapping(mapping)
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None
    return DrawnScenario(family.name, variant, int(seed), MappingProxyType(values), MappingProxyType(mapping), config)
