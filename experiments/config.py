"""Typed, validated experiment configs: YAML plus ``--set key.path=value`` overrides, into dataclasses.

A schema is a frozen dataclass. Field types may be bool, int, float, str, a `Literal`, a tuple of
floats, a nested schema, or a ``dict[str, schema]``; ``field(metadata={"range": (lo, hi)})`` bounds a
number. Unknown keys, wrong types and out-of-range values raise `ConfigError` naming the key path, the
value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from planner.errors import ConfigError

T = TypeVar("T")


def read_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(str(p), None, "an existing YAML config file")
    doc = yaml.safe_load(p.read_text())
    if not isinstance(doc, dict):
        raise ConfigError(str(p), type(doc).__name__, "a YAML mapping at the top level")
    return doc


def apply_overrides(doc: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``key.path=value`` strings (value parsed as YAML) to a copy of `doc`; keys must exist."""
    out = yaml.safe_load(yaml.safe_dump(doc))
    for item in overrides:
        key_path, sep, raw = item.partition("=")
        if not sep or not key_path:
            raise ConfigError(item, None, "an override of the form key.path=value")
        node = out
        keys = key_path.split(".")
        for depth, key in enumerate(keys):
            if not isinstance(node, dict) or key not in node:
                where = ".".join(keys[: depth + 1])
                known = sorted(node) if isinstance(node, dict) else []
                raise ConfigError(where, raw, f"an existing key (known here: {known})")
            if depth == len(keys) - 1:
                node[key] = yaml.safe_load(raw)
            else:
                node = node[key]
    return out


def build(schema: type[T], data: Any, path: str = "") -> T:
    """Validate `data` against the dataclass `schema`; missing keys take the field defaults."""
    if not isinstance(data, Mapping):
        raise ConfigError(path or "<root>", data, f"a mapping for {schema.__name__}")
    fields = {f.name: f for f in dataclasses.fields(schema)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(_join(path, unknown[0]), data[unknown[0]], f"one of the known keys {sorted(fields)}")
    hints = get_type_hints(schema)
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = _join(path, name)
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(key, None, "a value (this key is required)")
            continue
        values[name] = _coerce(hints[name], data[name], key, f.metadata)
    return schema(**values)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _coerce(tp: Any, value: Any, key: str, meta: Mapping[str, Any]) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key)  # type: ignore[arg-type]
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(key, value, f"one of {list(choices)}")
        return value
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(key, value, "a mapping")
        _, value_type = get_args(tp)
        return {str(k): _coerce(value_type, v, _join(key, str(k)), meta) for k, v in value.items()}
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(key, value, "a list of numbers")
        return tuple(_number(v, f"{key}[{i}]", float, meta) for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(key, value, "a schema without unions (internal: fix the schema)")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, value, "true or false")
        return value
    if tp is int or tp is float:
        return _number(value, key, tp, meta)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, value, "a string")
        return value
    raise ConfigError(key, value, f"a value of type {tp} (unsupported by the schema reader)")


def _number(value: Any, key: str, tp: type, meta: Mapping[str, Any]) -> Any:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, value, f"a number ({tp.__name__})")
    if tp is int and not float(value).is_integer():
        raise ConfigError(key, value, "an integer")
    if not math.isfinite(value):
        raise ConfigError(key, value, "a finite number")
    lo, hi = meta.get("range", (-math.inf, math.inf))
    if not lo <= value <= hi:
        raise ConfigError(key, value, f"a number in [{lo}, {hi}]")
    return tp(value)


def as_dict(cfg: Any) -> dict[str, Any]:
    """The resolved config as plain data, for saving beside the results."""
    return dataclasses.asdict(cfg)
