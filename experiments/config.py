"""Experiment configs: YAML plus ``--set key.path=value`` overrides, into typed frozen config classes.

A schema is a `planner.schema.config_dataclass`; keys a file leaves out take the field defaults. Unknown
keys, wrong types and out-of-range values raise `ConfigError` naming the key path, the value and what is
allowed.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import yaml

from planner.errors import ConfigError
from planner.schema import read_yaml, validate

__all__ = ["apply_overrides", "as_dict", "build", "read_yaml"]

T = TypeVar("T")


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
    """Validate `data` against the config class `schema`; missing keys take the field defaults."""
    return validate(schema, data, path)


def as_dict(cfg: Any) -> dict[str, Any]:
    """The resolved config as plain data, for saving beside the results."""
    return dataclasses.asdict(cfg)
