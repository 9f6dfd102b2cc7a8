"""Cells of ``report.md``: number formatting, counts with Wilson intervals, and the outcome vocabulary.

Shared by `experiments.report` (the markdown) and `experiments.report_plots` (the figures).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

NA = "n/a"  # a value our inputs do not hold

# Outcome classes of sim_bridge.grasp_eval.GraspOutcome, with the paper's counts' keys where it has one.
OUTCOMES = (("success", "n_success", "success"), ("miss", "n_miss", "miss_below_4mm"),
            ("fail", "n_fail", "fail_above_20mm"), ("held_elsewhere", "n_held_elsewhere", None),
            ("no_grasp", "n_no_grasp", None), ("error", "n_error", None))
# The stricter score (docs/scoring.md#suture-ready): not a class of its own (a suture-ready trial is also
# a success); the paper has no such number.
SUTURE_READY = ("suture_ready", "n_suture_ready", None)
# What the report's table and outcome plot compare with the paper: success and suture-ready side by side.
COMPARED = (OUTCOMES[0], SUTURE_READY, *OUTCOMES[1:])

# z of the two-sided 95 % normal quantile, for the Wilson interval of the success rate.
Z95 = 1.959963984540054

def lookup(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, Mapping):
            return None
        d = d.get(k)
    return d


def is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def is_vec3(v: Any) -> bool:
    return isinstance(v, list | tuple) and len(v) == 3 and all(is_number(x) for x in v)


def int_sort_key(v: Any) -> float:
    return float(v) if is_number(v) else math.inf


def fmt_num(v: Any) -> str:
    """A number for the tables: ints as they are, floats to 3 significant digits; anything else "n/a"."""
    if isinstance(v, bool) or v is None:
        return NA if v is None else str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return NA
        return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.3g}"
    return NA


def fmt_count(k: Any, n: Any) -> str:
    if not (is_number(k) and is_number(n)):
        return NA
    return f"{fmt_num(k)} / {fmt_num(n)} ({100.0 * k / n:.1f} %)" if n > 0 else f"{fmt_num(k)} / {fmt_num(n)}"


def fmt_wilson(k: Any, n: Any) -> str:
    if not (is_number(k) and is_number(n)) or n <= 0:
        return NA
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / (1 + Z95**2 / n)
    return f"{100 * max(0.0, centre - half):.1f} - {100 * min(1.0, centre + half):.1f} %"


def cell(v: Any) -> str:
    """Text safe inside a markdown table cell: one line, pipes escaped."""
    return str(v).replace("|", "\\|").replace("\n", " ")


def flatten_numbers(d: Mapping[str, Any], prefix: str = "", keep_none: bool = False) -> dict[str, Any]:
    """The numeric leaves of a nested mapping, keys joined with dots (booleans and text left out; None
    leaves kept only with `keep_none`)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(flatten_numbers(v, f"{prefix}{k}.", keep_none))
        elif is_number(v) or (keep_none and v is None):
            out[f"{prefix}{k}"] = v
    return out
