"""The bench's config (``configs/bench.yaml``): repeats, warm-up, and the targets items are checked against."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field

from planner.schema import Float, Int, Str, config_dataclass


@config_dataclass
class Target:
    """Upper bounds on an item's median and/or p99, in `unit`; an omitted bound is not checked."""

    unit: Literal["us", "ms", "s"] = "us"
    median_max: Float = Field(math.inf, ge=0.0, le=1e12)
    p99_max: Float = Field(math.inf, ge=0.0, le=1e12)
    source: Str = ""

    def as_json(self) -> dict[str, Any]:
        return {"unit": self.unit, "source": self.source,
                "median_max": None if math.isinf(self.median_max) else self.median_max,
                "p99_max": None if math.isinf(self.p99_max) else self.p99_max}

    def text(self) -> str:
        parts = [f"median <= {self.median_max:g}"] if math.isfinite(self.median_max) else []
        parts += [f"p99 <= {self.p99_max:g}"] if math.isfinite(self.p99_max) else []
        return " and ".join(parts) + f" {self.unit}"


@config_dataclass
class BenchConfig:
    job: Literal["bench"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)
    repeats: Int = Field(3000, ge=10, le=10_000_000)
    quick_repeats: Int = Field(100, ge=10, le=10_000_000)
    warmup: Int = Field(200, ge=0, le=1_000_000)
    targets: dict[str, Target] = Field(default_factory=dict)
