"""Compute on the sim clock (issue 13, item 4; docs/architecture.md, "Compute on the clock").

On the robot, perception, grasp planning and control take time while the world moves on. Here each takes a
FIXED latency from the trial config (`ComputeConfig`), never the measured wall time, so a trial's record does
not depend on the machine or on how many workers share it:

- perception: a delivered frame's estimate reaches the task `perception_s` after the tick the frame was
  delivered on (so no earlier than capture + camera latency + `perception_s`), one frame at a time (a
  frame waits while the previous one is still being processed);
- planning: the grasp plan is ready `planning_s` after PLAN starts; the arm holds its setpoint meanwhile
  (`servo.task.PickupTask.planning_latency_s`);
- control: a latency below one control period is ignored (the command computed at a tick is applied on that
  tick's zero-order hold: a 0.21 ms step is 10 % of the 2 ms tick and below the 1 ms physics step, so it
  cannot be represented); from one period up, each command is streamed `floor(control_s / period)` ticks
  late.

`enabled: false` (the default) makes every latency 0 and the episode identical to one without this module.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from pydantic import Field

from planner.schema import Bool, Float, config_dataclass
from sim_bridge.interfaces import StereoFrame

# Times within this of each other are the same tick [s]: tick times are k x period in floating point.
TICK_EPS_S = 1e-9


@config_dataclass
class ComputeConfig:
    enabled: Bool = False
    # The bench's medians (README, Performance; `needle-pickup bench`): perception_640x480 3.73 ms (stereo
    # pair -> filtered estimate), grasp_plan 11.75 ms (the warm-started NLP), control_step 0.21 ms
    # (PickupTask.step in FOLLOW with MPC N=10).
    perception_s: Float = Field(0.00373, ge=0.0, le=1.0)
    planning_s: Float = Field(0.01175, ge=0.0, le=10.0)
    control_s: Float = Field(0.00021, ge=0.0, le=1.0)


@dataclass(frozen=True)
class ComputeLatency:
    """The latencies an episode applies [s] (all 0 when the config is disabled) and the control delay [ticks]."""

    perception_s: float = 0.0
    planning_s: float = 0.0
    control_delay_ticks: int = 0

    @classmethod
    def from_config(cls, cfg: ComputeConfig | None, period_s: float) -> ComputeLatency:
        if cfg is None or not cfg.enabled:
            return cls()
        return cls(cfg.perception_s, cfg.planning_s, math.floor(cfg.control_s / period_s + TICK_EPS_S))


def compute_record(cfg: ComputeConfig, period_s: float) -> dict[str, Any]:
    """The record's ``compute`` field: the config and the control delay it gives at this control period."""
    lat = ComputeLatency.from_config(cfg, period_s)
    return {"enabled": cfg.enabled, "perception_s": cfg.perception_s, "planning_s": cfg.planning_s,
            "control_s": cfg.control_s, "control_delay_ticks": lat.control_delay_ticks}


class PerceptionQueue:
    """Delivered frames waiting for the (one) perception worker: each is done `latency_s` after it was
    delivered or after the previous one was done, whichever is later."""

    def __init__(self, latency_s: float) -> None:
        self.latency_s = latency_s
        self._pending: deque[tuple[float, StereoFrame]] = deque()
        self._busy_until = -math.inf

    def submit(self, frame: StereoFrame, t: float) -> None:
        """`frame` was delivered at sim time `t` [s]."""
        self._busy_until = max(t, self._busy_until) + self.latency_s
        self._pending.append((self._busy_until, frame))

    def ready(self, t: float) -> list[StereoFrame]:
        """The frames whose estimate is available at `t` [s], oldest first (removed from the queue)."""
        out = []
        while self._pending and self._pending[0][0] <= t + TICK_EPS_S:
            out.append(self._pending.popleft()[1])
        return out
