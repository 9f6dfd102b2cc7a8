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
- ``time_to_grasp_s``: from the start to the jaws closing on the needle (CLOSE entered) [s], and
  ``time_to_grasp_after_present_s``: from the end of the assistant's presentation to CLOSE [s].

Issue 16 (scenarios that separate DLS and MPC) adds, over the controller's own steps:

- ``constraint_activity``: share of controller steps with an MPC limit row active at the solution
  (``ServoCommand.active_rows > 0``: velocity, joint, cone, workspace rows) or a safety-filter event [-];
  ``qp_active_share`` the first alone
  (0 for DLS, which has no rows);
- ``filter_interventions``: the same count as ``clamps`` (kept under both names);
- ``servo_peak_joint_jerk_frac`` / ``servo_p99_joint_jerk_frac``: the jerk of the controller's own
  setpoints, over third differences whose 4 samples are consecutive controller steps (no Ruckig path or
  brake in them); split into ``filter_peak_joint_jerk_frac`` (windows with a step the filter changed)
  and ``law_peak_joint_jerk_frac`` (windows without), and ``brake_peak_joint_jerk_frac`` (windows of
  consecutive controller or brake outputs with a brake step in them: the hold's own jerk and its joins),
  and ``solved_peak_joint_jerk_frac`` (windows of 4 OSQP-solved MPC steps without a filter event: what the
  MPC's jerk limiter allows, servo.jerk; None for DLS);
- ``filter_event_steps``: controller steps with each kind of filter event (``clamp:velocity``,
  ``trim:velocity``, ``override:acceleration``, ``scale:rcm_cone``, ``scale:workspace``, ``scale:joint``):
  which limit bound;
- ``osqp_solved_share``: steps OSQP solved (source MPC) over the MPC controller's steps (None for DLS),
  and ``fallback_log``: (t [s], OSQP status) of each fallback step, the first `FALLBACK_LOG_CAP`.
"""

from __future__ import annotations

import math
from collections import Counter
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
# Two recorded steps are consecutive control ticks when their times differ by one period within this share
# of it (the stamps are the sim clock's, exact up to round-off; a skipped tick differs by a whole period).
TICK_TOLERANCE = 0.25
# Fallback steps listed in the record: enough to see when and why OSQP failed; the count has them all.
FALLBACK_LOG_CAP = 50


@dataclass
class ServoStep:
    t: float
    target_rc: Array  # (3,) [m]
    q: Array  # (6,) setpoint [rad, m]
    source: CommandSource
    solve_time_s: float
    iterations: int
    events: tuple[str, ...]
    solver_status: str = ""  # OSQP's status ('' for DLS)
    active_rows: int = 0  # MPC inequality rows active at the solution (0 for DLS)


@dataclass
class HoldStep:
    """One `brake` output: time [s], setpoint [rad, m] and the filter's events."""

    t: float
    q: Array
    events: tuple[str, ...]


class ServoRecorder:
    """A controller that records its own steps, stamped by `clock` (sim time [s], e.g. the world clock's
    ``now``: the controller itself has no clock); everything else is the wrapped controller's."""

    def __init__(self, controller: Controller, clock: Callable[[], float]) -> None:
        self.inner = controller
        self.clock = clock
        self.steps: list[ServoStep] = []
        self.holds: list[HoldStep] = []
        self.brakes = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def step(self, target: ServoTarget) -> ServoCommand:
        cmd = self.inner.step(target)
        self.steps.append(ServoStep(self.clock(), np.array(target.p_rc), cmd.q.copy(), cmd.source,
                                    cmd.solve_time_s, cmd.iterations, cmd.events, cmd.solver_status,
                                    cmd.active_rows))
        return cmd

    def brake(self) -> ServoCommand:
        cmd = self.inner.brake()
        self.brakes += 1
        self.holds.append(HoldStep(self.clock(), cmd.q.copy(), cmd.events))
        return cmd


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


def _consecutive_windows(t: Array, dt: float) -> Array:
    """Start indices k of the windows k..k+3 of 4 consecutive control ticks in the sorted times `t` [s]."""
    if len(t) < 4:
        return np.zeros(0, dtype=int)
    tick = np.abs(np.diff(t) - dt) <= TICK_TOLERANCE * dt
    return np.flatnonzero(tick[:-2] & tick[1:-1] & tick[2:])


def _window_jerk(psm: PSM, q: Array, starts: Array, dt: float) -> Array:
    """Per window k..k+3 of setpoints `q`: max over joints of |third difference| / dt^3 / max_jerk [-]."""
    if starts.size == 0:
        return np.zeros(0)
    d3 = q[starts + 3] - 3.0 * q[starts + 2] + 3.0 * q[starts + 1] - q[starts]
    return np.max(np.abs(d3) / dt ** 3 / psm.max_jerk, axis=1)


def _any_in_window(flags: NDArray[np.bool_], starts: NDArray[np.int_]) -> NDArray[np.bool_]:
    """Per window k..k+3: any of its 4 samples flagged."""
    return flags[starts] | flags[starts + 1] | flags[starts + 2] | flags[starts + 3]


def _peak(values: Array) -> float | None:
    return float(values.max()) if values.size else None


def _is_mpc(steps: list[ServoStep]) -> bool:
    """The MPC's steps are MPC or DLS_FALLBACK; the DLS controller's are DLS (a recorded step is never HOLD)."""
    return any(s.source in (CommandSource.MPC, CommandSource.DLS_FALLBACK) for s in steps)


def _controller_jerk(psm: PSM, recorder: ServoRecorder, dt: float) -> dict[str, float | None]:
    """The controller's own jerk figures (module docstring), from its recorded steps and brakes."""
    steps = recorder.steps
    out: dict[str, float | None] = {}
    t = np.array([s.t for s in steps])
    q = np.array([s.q for s in steps]) if steps else np.zeros((0, psm.n_joints))
    starts = _consecutive_windows(t, dt)
    jerk = _window_jerk(psm, q, starts, dt)
    filtered = _any_in_window(np.array([bool(s.events) for s in steps], dtype=bool), starts)
    out["servo_peak_joint_jerk_frac"] = _peak(jerk)
    out["servo_p99_joint_jerk_frac"] = _percentile(jerk, 99)
    out["filter_peak_joint_jerk_frac"] = _peak(jerk[filtered])
    out["law_peak_joint_jerk_frac"] = _peak(jerk[~filtered])
    solved = np.array([s.source is CommandSource.MPC for s in steps], dtype=bool)
    all_solved = ~_any_in_window(~solved, starts)
    out["solved_peak_joint_jerk_frac"] = _peak(jerk[all_solved & ~filtered]) if _is_mpc(steps) else None
    # Steps and brakes in time order (a step and a brake never share a tick: the task calls one of them).
    merged = sorted([(s.t, s.q, False) for s in steps] + [(h.t, h.q, True) for h in recorder.holds],
                    key=lambda x: x[0])
    if merged:
        tm = np.array([m[0] for m in merged])
        qm = np.array([m[1] for m in merged])
        sm = _consecutive_windows(tm, dt)
        braking = _any_in_window(np.array([m[2] for m in merged], dtype=bool), sm)
        out["brake_peak_joint_jerk_frac"] = _peak(_window_jerk(psm, qm, sm[braking], dt))
    else:
        out["brake_peak_joint_jerk_frac"] = None
    return out


def _event_kind(event: str) -> str:
    """'clamp:velocity:outer_yaw' -> 'clamp:velocity', 'scale:joint:insertion' -> 'scale:joint'."""
    return ":".join(event.split(":")[:2])


def servo_metrics(psm: PSM, recorder: ServoRecorder, stream: CommandStream, t_still: float | None,
                  t_close: float | None, t_presented: float | None = None) -> dict[str, Any]:
    """The per-trial block of the ablation (see the module docstring); `t_still`: when the assistant
    stopped moving the needle [s]; `t_close`: CLOSE entered [s]; `t_presented`: when the assistant's
    presentation ended [s]. The task calls the controller while it follows the needle (and, with
    ``task.grasp_moving``, on the closed-loop approach to the moving needle): the recorded steps are those.
    The control period is the stream's."""
    steps = recorder.steps
    q = np.array(stream.q) if stream.q else np.zeros((0, psm.n_joints))
    fallbacks = [s for s in steps if s.source is CommandSource.DLS_FALLBACK]
    is_mpc = _is_mpc(steps)
    clamps = sum(bool(s.events) for s in steps)
    out: dict[str, Any] = {
        "tracking_rms_mm": None, "settle_time_s": None,
        "limit_violations": limit_violations(psm, q, stream.dt),
        "clamps": clamps, "filter_interventions": clamps,
        "filter_event_steps": dict(sorted(Counter(k for s in steps for k in {_event_kind(e) for e in s.events})
                                          .items())),
        "fallbacks": len(fallbacks),
        "fallback_log": [[s.t, s.solver_status] for s in fallbacks[:FALLBACK_LOG_CAP]],
        "controller_steps": len(steps), "brake_steps": recorder.brakes,
        "constraint_activity": (sum(s.active_rows > 0 or bool(s.events) for s in steps) / len(steps)
                                if steps else None),
        "qp_active_share": sum(s.active_rows > 0 for s in steps) / len(steps) if steps else None,
        "osqp_solved_share": (sum(s.source is CommandSource.MPC for s in steps) / len(steps) if is_mpc else None),
        "peak_joint_speed_frac": None, "peak_joint_jerk_frac": None, "p99_joint_jerk_frac": None,
        **_controller_jerk(psm, recorder, stream.dt),
        "solve_time_ms": {"median": None, "p99": None},
        "time_to_grasp_s": t_close,
        "time_to_grasp_after_present_s": (None if t_close is None or t_presented is None
                                          else t_close - t_presented),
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
