"""Small summary helpers shared by the jobs: statistics of a list, and the flat view the CLI prints."""

from __future__ import annotations

from typing import Any

import numpy as np


def stats(values: list[float]) -> dict[str, float | None]:
    """Mean, median and max of `values`; None for each when there are none (JSON has no NaN)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}


def printable(summary: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """The summary for the command line's table: each nested block flattened to a dict of its numbers
    (keys joined with dots), text and lists kept as they are."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            numbers = {k: v for k, v in value.items() if isinstance(v, int | float) and not isinstance(v, bool)}
            if numbers:
                out[name] = numbers
            rest = {k: v for k, v in value.items() if k not in numbers}
            out.update(printable(rest, f"{name}."))
        else:
            out[name] = value
    return out
