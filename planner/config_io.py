"""Reading YAML config trees: typed checks whose errors name the key path, the value and what is allowed.

Shared by the planner's config loaders (`psm_params`, `grasp_config`).
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

from planner.errors import ConfigError


def mapping(node: Any, path: str, keys: Collection[str]) -> dict[str, Any]:
    """`node` as a mapping with exactly `keys`: an unknown or a missing key is a `ConfigError` naming it."""
    if not isinstance(node, dict):
        raise ConfigError(path or "<root>", node, "a mapping")
    for key in node:
        if key not in keys:
            raise ConfigError(f"{path}.{key}" if path else str(key), node[key], f"one of the known keys {list(keys)}")
    for key in keys:
        if key not in node:
            raise ConfigError(f"{path}.{key}" if path else key, None, "a value (this key is required)")
    return node


def number(node: Any, path: str, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> float:
    """`node` as a finite float in [lo, hi] (or (lo, hi] with `lo_open`), else a `ConfigError`."""
    if isinstance(node, bool) or not isinstance(node, int | float) or not math.isfinite(node):
        raise ConfigError(path, node, "a finite number")
    x = float(node)
    if x < lo or x > hi or (lo_open and x == lo):
        left = "(" if lo_open else "["
        raise ConfigError(path, node, f"a number in {left}{lo:g}, {hi:g}]")
    return x


def integer(node: Any, path: str, lo: int, hi: int) -> int:
    """`node` as an int in [lo, hi] (bools refused), else a `ConfigError`."""
    if isinstance(node, bool) or not isinstance(node, int) or not lo <= node <= hi:
        raise ConfigError(path, node, f"an integer in [{lo}, {hi}]")
    return int(node)
