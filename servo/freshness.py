"""How late the needle estimates arrive: a running measure of the stream's capture-to-delivery latency and
frame period, and the freshness limit tied to them (`TaskConfig.latency_aware`, docs/estimation.md).

With `latency_aware` the task predicts each estimate from its capture time to the control tick
(`estimation.state.NeedleEstimate.predicted_to`), so the latency itself costs no accuracy beyond the
prediction's. What makes an estimate stale is then the time *beyond* the stream's usual latency: frames
dropped or delayed. An estimate is fresh while

    age - latency <= margin_frames x frame_period      (age = t - capture time)

with `latency` and `frame_period` the medians of the last `window` deliveries. The median, not the mean or
the last value, so that one late or dropped frame does not move the limit; 25 deliveries is 1 s at the
paper's 25 Hz, so a changed pipeline latency is followed within ~0.5 s.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from estimation.state import NeedleEstimate


class StreamLatency:
    """Median capture-to-delivery latency and capture period over the last `window` new estimates."""

    def __init__(self, window: int) -> None:
        self._latency: deque[float] = deque(maxlen=window)
        self._period: deque[float] = deque(maxlen=window)
        self._last_capture: float | None = None

    def observe(self, t: float, estimate: NeedleEstimate | None) -> None:
        """The task holds `estimate` at control time `t` [s]; a new one (later capture time) is a delivery."""
        if estimate is None or (self._last_capture is not None and estimate.timestamp <= self._last_capture):
            return
        if self._last_capture is not None:
            self._period.append(estimate.timestamp - self._last_capture)
        self._last_capture = estimate.timestamp
        self._latency.append(max(t - estimate.timestamp, 0.0))

    @property
    def latency_s(self) -> float | None:
        """Median capture-to-delivery latency [s] (None before the first delivery)."""
        return float(np.median(self._latency)) if self._latency else None

    @property
    def frame_period_s(self) -> float | None:
        """Median interval between capture times [s] (None before the second delivery)."""
        return float(np.median(self._period)) if self._period else None

    def residual_age_limit(self, margin_frames: float, fallback_s: float) -> float:
        """The largest ``age - latency`` [s] still fresh: `margin_frames` frame periods, or `fallback_s`
        until a frame period has been measured."""
        period = self.frame_period_s
        return fallback_s if period is None else margin_frames * period

    def is_fresh(self, t: float, estimate: NeedleEstimate, margin_frames: float, fallback_s: float,
                 max_age_s: float) -> bool:
        """Fresh at control time `t` [s]: at most `max_age_s` old, and at most the residual-age limit
        older than the stream's latency."""
        age = t - estimate.timestamp
        latency = self.latency_s
        if age > max_age_s or latency is None:
            return False
        return age - latency <= self.residual_age_limit(margin_frames, fallback_s)
