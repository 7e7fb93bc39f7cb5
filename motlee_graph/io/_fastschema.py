"""A fast yes/no check for the small subset of JSON Schema (draft 2020-12) that the shipped schemas use.

jsonschema takes most of the time of reading or writing a log, so the codec first runs this compiled check
and asks jsonschema only when it fails, for the authoritative verdict and its error message. A schema that
uses any keyword outside the subset does not compile (:func:`compile_schema` returns None) and is always
checked by jsonschema. Tests check that both agree on many valid and broken messages.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["compile_schema"]

Check = Callable[[Any], bool]

_ANNOTATIONS = {"$schema", "$id", "$defs", "$comment", "title", "description", "default", "examples"}
_TYPES: dict[str, Check] = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "null": lambda v: v is None,
    "boolean": lambda v: isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "integer": lambda v: (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer()),
}


class _Unsupported(Exception):
    pass


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _compile(schema: Any, root: dict, depth: int = 0) -> Check:
    # One function on purpose: a flat list of the JSON-Schema keywords the shipped schemas use, each a few
    # lines that compile to one check; splitting it would only pass root and depth around.
    if depth > 32:
        raise _Unsupported("schema nested too deeply (recursive $ref?)")
    if schema is True:
        return lambda v: True
    if schema is False:
        return lambda v: False
    if not isinstance(schema, dict):
        raise _Unsupported(f"schema {schema!r}")
    checks: list[Check] = []
    for key, value in schema.items():
        if key in _ANNOTATIONS:
            continue
        if key == "$ref":
            if not (isinstance(value, str) and value.startswith("#/$defs/")):
                raise _Unsupported(f"$ref {value!r}")
            checks.append(_compile(root["$defs"][value.removeprefix("#/$defs/")], root, depth + 1))
        elif key == "type":
            names = [value] if isinstance(value, str) else list(value)
            tests = [_TYPES[name] for name in names]
            checks.append(tests[0] if len(tests) == 1 else lambda v, tests=tests: any(t(v) for t in tests))
        elif key == "const":
            if not (value is None or isinstance(value, str | bool) or _is_number(value)):
                raise _Unsupported("const of a container")
            if isinstance(value, bool) or value is None:
                checks.append(lambda v, c=value: v is c)
            elif isinstance(value, str):
                checks.append(lambda v, c=value: isinstance(v, str) and v == c)
            else:
                checks.append(lambda v, c=value: _is_number(v) and v == c)
        elif key in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
            compare = {
                "minimum": lambda v, c: v >= c,
                "maximum": lambda v, c: v <= c,
                "exclusiveMinimum": lambda v, c: v > c,
                "exclusiveMaximum": lambda v, c: v < c,
            }[key]
            checks.append(lambda v, c=value, f=compare: not _is_number(v) or f(v, c))
        elif key in ("minLength", "maxLength"):
            if key == "minLength":
                checks.append(lambda v, n=value: not isinstance(v, str) or len(v) >= n)
            else:
                checks.append(lambda v, n=value: not isinstance(v, str) or len(v) <= n)
        elif key in ("minItems", "maxItems"):
            if key == "minItems":
                checks.append(lambda v, n=value: not isinstance(v, list) or len(v) >= n)
            else:
                checks.append(lambda v, n=value: not isinstance(v, list) or len(v) <= n)
        elif key == "uniqueItems":
            if value:
                # Only for strings, where JSON equality is Python equality; anything else fails the fast
                # check, so that jsonschema decides.
                checks.append(
                    lambda v: not isinstance(v, list) or (all(isinstance(i, str) for i in v) and len(set(v)) == len(v))
                )
        elif key == "items":
            if "prefixItems" in schema:
                raise _Unsupported("prefixItems")
            if value == {"type": "number"}:  # the common case, flat numeric arrays: no call per item
                checks.append(lambda v: not isinstance(v, list) or all(type(i) is float or type(i) is int for i in v))
            else:
                checks.append(_each_item(_compile(value, root, depth + 1)))
        elif key == "required":
            names = tuple(value)
            checks.append(lambda v, names=names: not isinstance(v, dict) or all(n in v for n in names))
        elif key == "properties":
            checks.append(_each_property(tuple((name, _compile(sub, root, depth + 1)) for name, sub in value.items())))
        elif key == "additionalProperties":
            if "patternProperties" in schema:
                raise _Unsupported("patternProperties")
            known = frozenset(schema.get("properties", {}))
            extra = _compile(value, root, depth + 1)
            checks.append(
                lambda v, known=known, extra=extra: (
                    not isinstance(v, dict) or all(extra(item) for name, item in v.items() if name not in known)
                )
            )
        elif key == "oneOf":
            options = [_compile(sub, root, depth + 1) for sub in value]
            checks.append(lambda v, options=options: sum(1 for o in options if o(v)) == 1)
        else:
            raise _Unsupported(key)
    return checks[0] if len(checks) == 1 else _every(tuple(checks))


# Loops rather than all() over generators: the checks run for every message read or written, and a generator
# per object and per array costs more than the checks inside it.


def _every(checks: tuple[Check, ...]) -> Check:
    def check(v: Any) -> bool:
        for one in checks:
            if not one(v):
                return False
        return True

    return check


def _each_item(item: Check) -> Check:
    def check(v: Any) -> bool:
        if isinstance(v, list):
            for i in v:
                if not item(i):
                    return False
        return True

    return check


def _each_property(props: tuple[tuple[str, Check], ...]) -> Check:
    def check(v: Any) -> bool:
        if isinstance(v, dict):
            for name, one in props:
                if name in v and not one(v[name]):
                    return False
        return True

    return check


def compile_schema(schema: dict) -> Check | None:
    """A function telling whether a JSON value is valid against ``schema``, or None when the schema uses a
    keyword this subset does not implement."""
    try:
        return _compile(schema, schema)
    except (_Unsupported, KeyError):
        return None
