"""One benchmark item of ``needle-pickup bench``, how it is timed, and the statistics every block reports.

Every timing in the bench goes through `time_item` (items) or `timed` (the comparisons' own loops), and
every summary through `stats`, so all numbers are taken the same way: ``perf_counter_ns`` around one call.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

UNIT_SCALE = {"us": 1e6, "ms": 1e3, "s": 1.0}  # units per second
R = TypeVar("R")


@dataclass
class Item:
    """One benchmark: `call(i)` runs the i-th input; the time of each call is one sample.

    Mutable on purpose: a builder creates the item, then binds a `call` that appends to its `counts`.

    Attributes:
        count_name: name of the machine-independent count that `call` appends to `counts` (-1 = failure).
        max_n: cap on timed calls for slow items (each call is a full solve or render).
        warmup_n: override of the warm-up count (0 for stateful sequences).
        extra: given the samples (in `unit`), extra JSON fields of the item (e.g. a real-time factor).
        finish: called once after its group is timed (e.g. to close a simulator).
    """

    name: str
    what: str
    call: Callable[[int], Any]
    unit: str = "us"
    count_name: str | None = None
    counts: list[int] = field(default_factory=list)
    max_n: int | None = None
    warmup_n: int | None = None
    extra: Callable[[NDArray[np.float64]], dict[str, Any]] | None = None
    finish: Callable[[], None] | None = None


def no_call(i: int) -> None:
    """Placeholder `Item.call` until the builder binds the real one (which needs the item's `counts`)."""


def time_item(item: Item, repeats: int, warmup: int) -> NDArray[np.float64]:
    """Warm up, then time `repeats` calls one by one (``perf_counter_ns``); samples in the item's unit."""
    if item.max_n is not None:
        repeats, warmup = min(repeats, item.max_n), min(warmup, max(item.max_n // 10, 1))
    if item.warmup_n is not None:
        warmup = item.warmup_n
    for i in range(warmup):
        item.call(i)
    out = np.empty(repeats)
    clock = time.perf_counter_ns
    for i in range(repeats):
        t0 = clock()
        item.call(i)
        out[i] = clock() - t0
    return out * 1e-9 * UNIT_SCALE[item.unit]


def timed(call: Callable[..., R], *args: Any) -> tuple[R, float]:
    """``call(*args)`` and its wall time [ms] (``perf_counter_ns``), for loops that time inside their own logic."""
    t0 = time.perf_counter_ns()
    result = call(*args)
    return result, (time.perf_counter_ns() - t0) * 1e-6


def stats(x: Sequence[float] | NDArray[np.float64], *, p99: bool = True, p95: bool = False,
          maximum: bool = True) -> dict[str, float] | None:
    """Median (and p99, p95, max as asked) of `x` as plain floats; None for an empty sample."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return None
    out = {"median": float(np.median(a))}
    if p99:
        out["p99"] = float(np.percentile(a, 99))
    if p95:
        out["p95"] = float(np.percentile(a, 95))
    if maximum:
        out["max"] = float(a.max())
    return out
