"""The bench's config (``configs/bench.yaml``): repeats, warm-up, and the targets items are checked against."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal


@dataclass(frozen=True)
class Target:
    """Upper bounds on an item's median and/or p99, in `unit`; an omitted bound is not checked."""

    unit: Literal["us", "ms", "s"] = "us"
    median_max: float = field(default=math.inf, metadata={"range": (0.0, 1e12)})
    p99_max: float = field(default=math.inf, metadata={"range": (0.0, 1e12)})
    source: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"unit": self.unit, "source": self.source,
                "median_max": None if math.isinf(self.median_max) else self.median_max,
                "p99_max": None if math.isinf(self.p99_max) else self.p99_max}

    def text(self) -> str:
        parts = [f"median <= {self.median_max:g}"] if math.isfinite(self.median_max) else []
        parts += [f"p99 <= {self.p99_max:g}"] if math.isfinite(self.p99_max) else []
        return " and ".join(parts) + f" {self.unit}"


@dataclass(frozen=True)
class BenchConfig:
    job: Literal["bench"]
    seed: int = field(default=0, metadata={"range": (0, 2**31 - 1)})
    repeats: int = field(default=3000, metadata={"range": (10, 10_000_000)})
    quick_repeats: int = field(default=100, metadata={"range": (10, 10_000_000)})
    warmup: int = field(default=200, metadata={"range": (0, 1_000_000)})
    targets: dict[str, Target] = field(default_factory=dict)
