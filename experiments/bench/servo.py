"""Bench items of the servo: controller steps (MPC N=10/20, DLS; the MPC on a moving, predicted goal), the
task's whole control step, and MPC against DLS on the same states (the ``comparisons.mpc_vs_dls`` block).

The control step and the comparison run at the trial's 500 Hz (configs/default.yaml servo.control_rate_hz,
equal to sim_default.yaml physics.control_rate) with the controllers' default configs.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from estimation.state import NeedleEstimate, TrackerCounters, TrackStatus
from experiments.bench.item import Item, no_call, stats, timed
from planner.frames import so3_exp, transform
from planner.kinematics import PSM

CONTROL_RATE_HZ = 500.0  # the trial's servo rate (configs/default.yaml)
ESTIMATE_RATE_HZ = 25.0  # estimates arrive with the endoscope's frames (the paper's 25 fps)
GOAL_EVERY_STEPS = 500  # controller items: the target jumps to a new random point this often
N_GOALS = 64
# The needle of tests/servo/test_task.py, in /rc (= /ws = /ee here) [m], wandering like the trial's
# assistant (configs/default.yaml: 5 mm at up to 0.5 Hz); never still, so the task stays in FOLLOW.
CENTRE_RC = np.array([-0.01, 0.005, -0.14])
WANDER_M = 0.005
WANDER_HZ = 0.5


def controller_items(psm: PSM, seed: int) -> list[Item]:
    """Controller steps inside closed-loop runs toward random reachable targets (warm starts as in use).

    Every `GOAL_EVERY_STEPS` steps the target jumps to a new random point, so transients (many active
    constraints) and steady tracking both appear in the sample. Counts: OSQP iterations; -1 marks a DLS
    fallback.
    """
    from servo import make_controller
    from servo.config import MPCConfig, ServoConfig
    from servo.types import ServoTarget

    rng = np.random.default_rng(seed)
    lo = psm.cartesian_lower.copy()
    lo[psm.insertion_index] = 0.08
    goals = [ServoTarget.position(psm.fk(q)[:3, 3])
             for q in rng.uniform(lo * 0.5, psm.upper * 0.5, (N_GOALS, psm.n_joints))]

    def make(kind: str, horizon: int) -> Item:
        ctrl = make_controller(kind, ServoConfig(mpc=MPCConfig(horizon=horizon)), psm)  # type: ignore[arg-type]
        ctrl.reset(psm.q_home)
        mpc = kind == "mpc"
        item = Item(f"{kind}_step" + (f"_n{horizon}" if mpc else ""),
                    f"{kind.upper()} control step incl. safety filter" + (f", N={horizon}" if mpc else ""),
                    no_call, count_name="osqp_iterations" if mpc else None)

        def call(i: int) -> None:
            cmd = ctrl.step(goals[(i // GOAL_EVERY_STEPS) % len(goals)])
            if mpc:
                item.counts.append(cmd.iterations if cmd.source.value == "mpc" else -1)

        item.call = call
        return item

    return [make("mpc", 10), make("mpc", 20), make("dls", 10), predicted_reference_item(psm)]


# A moving, turning pose goal (issue 16): the wandering needle's grasp pose, 10 mm and 0.1 rad at 0.5 Hz
# (~30 mm/s and ~0.3 rad/s peak), ahead of the tip, with its velocities as the filter would hand them.
PREDICTED_AMPLITUDE_M = 0.010
PREDICTED_ANGLE_RAD = 0.1
PREDICTED_HZ = 0.5


def predicted_reference_item(psm: PSM) -> Item:
    """`mpc_step_predicted_n10`: the MPC step (N=10, 1 kHz, jerk limiter on, with the safety filter) on a
    pose goal moving and turning with its constant-velocity prediction (`ServoTarget.moving(v, w)`), in a
    closed loop from home. Counts: OSQP iterations; -1 marks a DLS fallback."""
    from servo import make_controller
    from servo.config import MPCConfig, ServoConfig
    from servo.types import ServoTarget

    cfg = ServoConfig(mpc=MPCConfig(horizon=10, jerk_limit_scale=1.5))  # as the issue-16 scenario configs
    ctrl = make_controller("mpc", cfg, psm)
    ctrl.reset(psm.q_home)
    T0 = psm.fk(psm.q_home)
    axis = np.array([0.6, 0.0, 0.8])
    w_hz = 2.0 * math.pi * PREDICTED_HZ
    statuses: Counter[str] = Counter()
    item = Item("mpc_step_predicted_n10", "MPC control step incl. jerk limiter and safety filter, N=10, on a moving "
                "and turning goal with its velocities (issue 16)", no_call, count_name="osqp_iterations")

    def call(i: int) -> None:
        t = (i + 1) * cfg.dt
        s, c = math.sin(w_hz * t), math.cos(w_hz * t)
        wander = np.array([s, math.sin(0.7 * w_hz * t), 0.5 * math.sin(1.3 * w_hz * t)])
        wander_rate = w_hz * np.array([c, 0.7 * math.cos(0.7 * w_hz * t), 0.65 * math.cos(1.3 * w_hz * t)])
        R = so3_exp(axis * PREDICTED_ANGLE_RAD * s) @ T0[:3, :3]
        goal = ServoTarget(T0[:3, 3] + PREDICTED_AMPLITUDE_M * wander, R).moving(
            PREDICTED_AMPLITUDE_M * wander_rate, axis * PREDICTED_ANGLE_RAD * w_hz * c)
        cmd = ctrl.step(goal)
        statuses[cmd.solver_status or cmd.source.value] += 1
        item.counts.append(cmd.iterations if cmd.source.value == "mpc" else -1)

    def extra(samples: NDArray[np.float64]) -> dict[str, Any]:
        n = sum(statuses.values())
        solved = sum(v for k, v in statuses.items() if k == "solved")
        return {"osqp_status": dict(statuses), "solved_share": solved / n if n else None}

    item.call = call
    item.extra = extra
    return item


# ------------------------------------------------------------------------------ the task's control step

def _wandering_centre(t: float) -> NDArray[np.float64]:
    w = 2.0 * math.pi * WANDER_HZ * t
    return CENTRE_RC + WANDER_M * np.array([math.sin(w), math.sin(0.7 * w), 0.5 * math.sin(1.3 * w)])


def _estimate(t: float) -> NeedleEstimate:
    return NeedleEstimate(timestamp=t, status=TrackStatus.TRACKING, still=False,
                          T_ee_needle=transform(np.eye(3), _wandering_centre(t)), T_rc_needle=None, covariance=None,
                          velocity=None, angular_velocity=None, observations=(), update=None, still_frames=0,
                          counters=TrackerCounters())


class _NoPlanner:
    """The task never plans here (the needle never rests); planning is timed by `grasp_plan`."""

    def plan(self, T_rc_needle: NDArray[np.float64], q_current: NDArray[np.float64]) -> Any:
        raise RuntimeError("the control-step bench must stay in FOLLOW (the needle never rests)")


def control_step_item(psm: PSM, n_ticks: int) -> Item:
    """`PickupTask.step(t, estimate)` in FOLLOW with the MPC controller at 500 Hz: estimate in, command out.

    The PBVS error (eq. 1 with the 25 mm standoff), the MPC solve (N=10), the safety filter and the
    task's bookkeeping; no image processing. Estimates of a wandering needle arrive at 25 Hz (the newest
    is handed to every tick, as in the trial); T_rc_ws = T_ws_ee = I. A stateful sequence from home,
    so the sample holds the initial transient and steady following. Count: OSQP iterations per tick;
    -1 marks a tick that did not come from an MPC solve (DLS fallback or hold).
    """
    from servo import make_controller
    from servo.config import ServoConfig
    from servo.task import PickupTask, TaskState

    ctrl = make_controller("mpc", ServoConfig(control_rate_hz=CONTROL_RATE_HZ), psm)
    statuses: Counter[str] = Counter()
    item = Item("control_step", "closed-loop control step excl. images: PickupTask.step in FOLLOW, MPC N=10, "
                "500 Hz", no_call, unit="ms", count_name="osqp_iterations", warmup_n=0)
    step = ctrl.step

    def recording_step(target: Any) -> Any:
        cmd = step(target)
        statuses[cmd.solver_status or cmd.source.value] += 1
        item.counts.append(cmd.iterations if cmd.source.value == "mpc" else -1)
        return cmd

    ctrl.step = recording_step  # type: ignore[method-assign]  # counts only; the task sees the same commands
    eye = np.eye(4)
    task = PickupTask(psm, ctrl, _NoPlanner(), eye, eye)
    task.start(0.0, psm.q_home)
    dt = 1.0 / CONTROL_RATE_HZ
    n_est = int(n_ticks * dt * ESTIMATE_RATE_HZ) + 2
    estimates = [_estimate(k / ESTIMATE_RATE_HZ) for k in range(n_est)]

    def call(i: int) -> None:
        t = (i + 1) * dt
        task.step(t, estimates[int(t * ESTIMATE_RATE_HZ + 1e-9)])

    def extra(samples: NDArray[np.float64]) -> dict[str, Any]:
        return {"osqp_status": dict(statuses), "task_state": task.state.value,
                "stayed_in_follow": task.state is TaskState.FOLLOW}

    item.call = call
    item.extra = extra
    return item


# -------------------------------------------------------------------------------------- MPC vs DLS

# The shared state sequence: the joints swing about home (outer yaw, outer pitch, insertion) at 0.5 Hz,
# a tip speed of ~20 mm/s like the wandering needle; the target is where that path is 50 ms later,
# so every state starts ~1 mm behind its target.
SWING = np.array([0.04, 0.03, 0.005, 0.0, 0.0, 0.0])  # [rad, rad, m, rad, rad, rad]
SWING_HZ = 0.5
LEAD_S = 0.05
TRANSIENT_S = 0.5  # closed-loop errors are taken after this settling time from home


@dataclass(frozen=True)
class _Path:
    psm: PSM

    def q(self, t: float) -> NDArray[np.float64]:
        return self.psm.q_home + SWING * math.sin(2.0 * math.pi * SWING_HZ * t)

    def qd(self, t: float) -> NDArray[np.float64]:
        w = 2.0 * math.pi * SWING_HZ
        return SWING * w * math.cos(w * t)

    def target(self, t: float) -> NDArray[np.float64]:
        return self.psm.fk(self.q(t + LEAD_S))[:3, 3]


def controller_comparison(psm: PSM, n_steps: int) -> dict[str, Any]:
    """MPC (N=10) and DLS on the same inputs, at 500 Hz, both with their safety filter.

    - ``same_states``: at every tick both laws get the same setpoint state (q, qd) of the swinging path
      and the same target 50 ms ahead on it; reported: step time, the tip's distance to the target after
      the step, and how much of the gap the step closed. The state is written into each controller
      between steps (its setpoint; the MPC keeps its warm start, as in a closed loop). In these states
      both laws ask for more than the safety filter allows in one tick (see ``safety_events``), so their
      one-step errors nearly coincide: the step time is the figure here.
    - ``closed_loop``: each law in its own loop from home, chasing the same moving target; reported: the
      tip-to-target distance after `TRANSIENT_S`.
    """
    from servo import make_controller
    from servo.config import ServoConfig
    from servo.types import ServoTarget

    cfg = ServoConfig(control_rate_hz=CONTROL_RATE_HZ)
    dt = cfg.dt
    path = _Path(psm)
    ts = [(k + 1) * dt for k in range(n_steps)]
    targets = [path.target(t) for t in ts]
    out: dict[str, Any] = {"rate_hz": CONTROL_RATE_HZ, "n": n_steps,
                           "inputs": f"joint swing {SWING.tolist()} at {SWING_HZ} Hz about home, target {LEAD_S} s "
                                     "ahead on the path"}
    same: dict[str, Any] = {}
    loop: dict[str, Any] = {}
    for kind in ("mpc", "dls"):
        ctrl = make_controller(kind, cfg, psm)  # type: ignore[arg-type]
        ctrl.reset(path.q(0.0), path.qd(0.0))
        times, err, gain, iters = np.empty(n_steps), np.empty(n_steps), np.empty(n_steps), []
        events: Counter[str] = Counter()
        for k, t in enumerate(ts):
            q, qd = path.q(t - dt), path.qd(t - dt)
            ctrl._q, ctrl._qd = q.copy(), qd.copy()  # the shared state (see the docstring)
            goal = ServoTarget.position(targets[k])
            cmd, times[k] = timed(ctrl.step, goal)
            before = float(np.linalg.norm(psm.fk(q)[:3, 3] - targets[k]))
            err[k] = float(np.linalg.norm(psm.fk(cmd.q)[:3, 3] - targets[k]))
            gain[k] = before - err[k]
            iters.append(cmd.iterations if cmd.source.value == "mpc" else -1)
            events.update(str(e) for e in cmd.events)
        same[kind] = {"step_ms": stats(times), "tip_error_after_step_mm": stats(err * 1e3),
                      "error_closed_per_step_um": stats(gain * 1e6), "safety_events": dict(events)}
        if kind == "mpc":
            it = np.array(iters)
            same[kind]["osqp_iterations"] = {"median": float(np.median(it[it >= 0])) if (it >= 0).any() else None,
                                             "fallbacks": int((it < 0).sum())}
        ctrl = make_controller(kind, cfg, psm)  # type: ignore[arg-type]
        ctrl.reset(psm.q_home)
        times, err = np.empty(n_steps), np.empty(n_steps)
        events = Counter()
        for k in range(n_steps):
            goal = ServoTarget.position(targets[k])
            cmd, times[k] = timed(ctrl.step, goal)
            err[k] = float(np.linalg.norm(psm.fk(cmd.q)[:3, 3] - targets[k]))
            events.update(str(e) for e in cmd.events)
        settled = err[np.array(ts) >= TRANSIENT_S]
        loop[kind] = {"step_ms": stats(times), "tip_error_mm": stats(settled * 1e3), "safety_events": dict(events)}
    out["same_states"] = same
    out["closed_loop"] = loop
    return out
