"""What the servo did during one trial: the ablation's metrics (issue 7), from the streamed commands.

`ServoRecorder` wraps the trial's controller (the task calls it exactly as it calls the controller) and
keeps each controller step: time (from the trial's clock), target, setpoint, source, solver status and
time, safety events.
`CommandStream` keeps every setpoint streamed to the arm (``servo_jp``), whoever made it (controller,
Ruckig or the brake). `servo_metrics` turns both into the per-trial block of the ablation:

- ``tracking_rms_mm``: RMS of |FK(setpoint) - target| over the controller's FOLLOW steps [mm] (the lag
  of the law behind the moving target; the estimator's error is not in it);
- ``settle_time_s``: from the needle coming to rest to the last time the tracking error was above
  `SETTLE_TOLERANCE_M` [s] (None when the needle never rested while the controller followed it);
- ``limit_violations``: streamed setpoints outside a joint limit, the RCM insertion rule, or the
  velocity limit (must be 0, whatever the controller);
- ``clamps``: controller steps whose command the safety filter changed (clamped, trimmed, scaled or
  overridden), and ``fallbacks``: MPC steps that fell back to DLS;
- ``peak_joint_speed_frac``: max |qd_j| / max_velocity_j over the stream [-];
- ``peak_joint_jerk_frac``: max |d^3 q_j / dt^3| / max_jerk_j by finite differences of the stream at the
  control rate [-], and ``p99_joint_jerk_frac`` (the peak is one sample; the p99 is the typical worst);
- ``solve_time_ms``: median and p99 of the controller's solve time [ms];
- ``time_to_grasp_s``: from the start to the jaws closing on the needle (CLOSE entered) [s].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.kinematics import PSM
from servo.controller import Controller
from servo.types import CommandSource, ServoCommand, ServoTarget

Array = NDArray[np.float64]

# Tracking counts as settled within 0.5 mm: half the 1 mm accuracy of a calibrated dVRK (docs/reality-gap.md), well
# under the 4 mm "miss" radius of the paper's scoring.
SETTLE_TOLERANCE_M = 0.0005
# A setpoint may exceed a limit by this much and still count as inside (float round-off of the filter).
LIMIT_SLACK = 1e-9


@dataclass
class ServoStep:
    t: float
    target_rc: Array  # (3,) [m]
    q: Array  # (6,) setpoint [rad, m]
    source: CommandSource
    solve_time_s: float
    iterations: int
    events: tuple[str, ...]


class ServoRecorder:
    """A controller that records its own steps, stamped by `clock` (sim time [s], e.g. the world clock's
    ``now``: the controller itself has no clock); everything else is the wrapped controller's."""

    def __init__(self, controller: Controller, clock: Callable[[], float]) -> None:
        self.inner = controller
        self.clock = clock
        self.steps: list[ServoStep] = []
        self.brakes = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def step(self, target: ServoTarget) -> ServoCommand:
        cmd = self.inner.step(target)
        self.steps.append(ServoStep(self.clock(), np.array(target.p_rc), cmd.q.copy(), cmd.source,
                                    cmd.solve_time_s, cmd.iterations, cmd.events))
        return cmd

    def brake(self) -> ServoCommand:
        self.brakes += 1
        return self.inner.brake()


@dataclass
class CommandStream:
    """Every ``servo_jp`` setpoint streamed to the arm, one per control tick."""

    dt: float
    q: list[Array] = field(default_factory=list)

    def append(self, q: Array) -> None:
        self.q.append(np.array(q, dtype=float))


def _percentile(values: Array, p: float) -> float | None:
    return float(np.percentile(values, p)) if values.size else None


def limit_violations(psm: PSM, q: Array, dt: float) -> int:
    """Setpoints (rows of `q`) outside a joint limit, the RCM insertion rule, or (by their difference
    from the previous setpoint) the velocity limit."""
    if q.size == 0:
        return 0
    bad = np.any(q < psm.cartesian_lower - LIMIT_SLACK, axis=1) | np.any(q > psm.upper + LIMIT_SLACK, axis=1)
    if len(q) > 1:
        speed = np.abs(np.diff(q, axis=0)) / dt
        bad[1:] |= np.any(speed > psm.max_velocity * (1.0 + 1e-6) + LIMIT_SLACK, axis=1)
    return int(bad.sum())


def servo_metrics(psm: PSM, recorder: ServoRecorder, stream: CommandStream, t_still: float | None,
                  t_close: float | None) -> dict[str, Any]:
    """The per-trial block of the ablation (see the module docstring); `t_still`: when the assistant
    stopped moving the needle [s]; `t_close`: CLOSE entered [s]. The task calls the controller only
    while it follows the needle, so every recorded step is a FOLLOW step."""
    steps = recorder.steps
    q = np.array(stream.q) if stream.q else np.zeros((0, psm.n_joints))
    out: dict[str, Any] = {
        "tracking_rms_mm": None, "settle_time_s": None,
        "limit_violations": limit_violations(psm, q, stream.dt),
        "clamps": sum(bool(s.events) for s in recorder.steps),
        "fallbacks": sum(s.source is CommandSource.DLS_FALLBACK for s in recorder.steps),
        "controller_steps": len(recorder.steps), "brake_steps": recorder.brakes,
        "peak_joint_speed_frac": None, "peak_joint_jerk_frac": None, "p99_joint_jerk_frac": None,
        "solve_time_ms": {"median": None, "p99": None},
        "time_to_grasp_s": t_close,
    }
    if steps:
        tip = np.array([psm.fk(s.q)[:3, 3] for s in steps])
        err = np.linalg.norm(tip - np.array([s.target_rc for s in steps]), axis=1)
        out["tracking_rms_mm"] = float(math.sqrt(float(np.mean(err ** 2)))) * 1e3
        if t_still is not None:
            t = np.array([s.t for s in steps])
            after = t >= t_still
            if after.any():
                above = np.flatnonzero(after & (err > SETTLE_TOLERANCE_M))
                out["settle_time_s"] = float(t[above[-1]] - t_still) if above.size else 0.0
        solve = np.array([s.solve_time_s for s in recorder.steps]) * 1e3
        out["solve_time_ms"] = {"median": _percentile(solve, 50), "p99": _percentile(solve, 99)}
    if len(q) > 1:
        qd = np.diff(q, axis=0) / stream.dt
        out["peak_joint_speed_frac"] = float(np.max(np.abs(qd) / psm.max_velocity))
    if len(q) > 3:
        jerk = np.abs(np.diff(q, n=3, axis=0)) / stream.dt ** 3 / psm.max_jerk
        per_tick = jerk.max(axis=1)
        out["peak_joint_jerk_frac"] = float(per_tick.max())
        out["p99_joint_jerk_frac"] = float(np.percentile(per_tick, 99))
    return out
