"""One benchmark item of ``needle-pickup bench`` and how it is timed (shared by the ``bench_*`` modules)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

UNIT_SCALE = {"us": 1e6, "ms": 1e3, "s": 1.0}


@dataclass
class Item:
    """One benchmark: `call(i)` runs the i-th input; the time of each call is one sample.

    Attributes:
        count_name: name of the machine-independent count that `call` appends to `counts` (-1 = failure).
        max_n: cap on timed calls for slow items (each call is a full solve or render).
        warmup_n: override of the warm-up count (0 for stateful sequences).
        extra: given the samples (in `unit`), extra JSON fields of the item (e.g. a real-time factor).
        finish: called once after timing (e.g. to close a simulator).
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
