"""Jerk-limited joint trajectories with Ruckig, chained through waypoints and sampled at a control rate.

The PyPI Ruckig wheel sends intermediate-waypoint problems to a cloud service, which does not work
offline (docs/stack.md), so a path through waypoints is a chain of state-to-state segments:
rest-to-rest by default, which is also the paper's three-step path (home, pre-grasp, grasp, home).

The limits are the dVRK's ``move_jp`` velocity and acceleration limits from the PSM config, with the
jerk limit chosen there (max_acceleration / 0.1 s; the dVRK publishes none). The position range is the
joint range with the insertion >= the RCM rule (45 mm, `PSM.cartesian_lower`).

`plan_move` and `check_path` are the task's planned motion (servo/task.py): a segment, time-scaled to a
minimum duration if asked, then every sample it will stream checked against the command rules
(`planner.command_rules`) before it starts; a path that would leave them is refused (`PathOutsideLimits`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ruckig import InputParameter, Result, Ruckig, RuckigError, Trajectory

from planner.checks import as_vector, readonly_array
from planner.command_rules import CommandRules
from planner.errors import InvalidInput, JointLimitError, PathOutsideLimits, TrajectoryError
from planner.kinematics import PSM

JAW_NAME = "jaw"



@dataclass(frozen=True)
class MotionLimits:
    """Per-DoF position range and velocity, acceleration and jerk limits [rad or m, per s^k]."""

    names: tuple[str, ...]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    max_velocity: NDArray[np.float64]
    max_acceleration: NDArray[np.float64]
    max_jerk: NDArray[np.float64]

    @property
    def n_dof(self) -> int:
        return len(self.names)

    @classmethod
    def for_psm(cls, psm: PSM, include_jaw: bool = True) -> MotionLimits:
        """The PSM's 6 joints, and the jaw as a 7th DoF when `include_jaw` (the dVRK moves both).

        The insertion's lower bound is the RCM rule (`PSM.cartesian_lower`, 45 mm), not the joint's 0."""
        jaw = psm.params.jaw
        extra = [(JAW_NAME, jaw.lower, jaw.upper, jaw.max_velocity, jaw.max_acceleration, jaw.max_jerk)]
        rows = [(j.name, lo, j.upper, j.max_velocity, j.max_acceleration, j.max_jerk)
                for j, lo in zip(psm.params.joints, psm.cartesian_lower.tolist(), strict=True)]
        rows += extra if include_jaw else []
        cols = list(zip(*rows, strict=True))
        return cls(tuple(cols[0]), *(readonly_array(c) for c in cols[1:]))


@dataclass(frozen=True)
class JointState:
    """Position, velocity and acceleration of every DoF at one instant."""

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]


@dataclass(frozen=True)
class TrajectorySamples:
    """A trajectory sampled at a fixed rate: times (k,) [s] and states (k, n). The last sample is the end."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]


class JointTrajectory:
    """A chain of Ruckig segments, played back by time from 0 to `duration` [s]."""

    def __init__(self, segments: list[Trajectory], limits: MotionLimits) -> None:
        if not segments:
            raise InvalidInput("a JointTrajectory needs at least one segment")
        self._segments = segments
        self.limits = limits
        durations = np.array([s.duration for s in segments])
        self.segment_start_times = readonly_array(np.concatenate(([0.0], np.cumsum(durations)[:-1])))
        self.segment_durations = readonly_array(durations)
        self.duration = float(durations.sum())

    @property
    def n_segments(self) -> int:
        return len(self._segments)

    def at_time(self, t: float) -> JointState:
        """The state at time `t` [s], 0 <= t <= duration; outside that range raises `InvalidInput`."""
        if not (math.isfinite(t) and -1e-12 <= t <= self.duration + 1e-12):
            raise InvalidInput(f"t = {t!r} s is outside the trajectory's time range [0, {self.duration:.6g}]")
        k = int(np.searchsorted(self.segment_start_times, t, side="right")) - 1
        k = min(max(k, 0), self.n_segments - 1)
        local = min(max(t - self.segment_start_times[k], 0.0), self.segment_durations[k])
        q, qd, qdd = self._segments[k].at_time(local)
        return JointState(np.array(q), np.array(qd), np.array(qdd))

    def extremum_times(self) -> NDArray[np.float64]:
        """The times [s] of every DoF's position minimum and maximum in every segment (Ruckig's extrema)."""
        t = [t0 + ext_t for t0, seg in zip(self.segment_start_times.tolist(), self._segments, strict=True)
             for e in seg.position_extrema for ext_t in (e.t_min, e.t_max)]
        return np.clip(np.array(t), 0.0, self.duration)

    def sample_at(self, times: ArrayLike) -> TrajectorySamples:
        """The states at the given times [s] (each in [0, duration])."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        if not (np.isfinite(t).all() and (t >= -1e-12).all() and (t <= self.duration + 1e-12).all()):
            raise InvalidInput(f"sample times must be within the trajectory's time range [0, {self.duration:.6g}]")
        out = np.empty((3, t.size, self.limits.n_dof))
        seg = np.clip(np.searchsorted(self.segment_start_times, t, side="right") - 1, 0, self.n_segments - 1)
        for i, (ti, k) in enumerate(zip(t.tolist(), seg.tolist(), strict=True)):
            local = min(max(ti - self.segment_start_times[k], 0.0), self.segment_durations[k])
            out[0, i], out[1, i], out[2, i] = self._segments[k].at_time(local)
        return TrajectorySamples(t=t, q=out[0], qd=out[1], qdd=out[2])

    def sample(self, rate_hz: float) -> TrajectorySamples:
        """Samples every ``1 / rate_hz`` s from 0, plus the exact end state as the last sample."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise InvalidInput(f"rate_hz = {rate_hz!r}: must be finite and > 0")
        dt = 1.0 / rate_hz
        n = math.floor(self.duration / dt + 1e-9) + 1
        t = np.arange(n) * dt
        if self.duration - t[-1] > 1e-12:
            t = np.append(t, self.duration)
        else:
            t[-1] = self.duration
        return self.sample_at(t)


class TrajectoryPlanner:
    """Plans Ruckig segments under fixed `MotionLimits`; reuses one Ruckig instance (no per-call setup)."""

    def __init__(self, limits: MotionLimits) -> None:
        self.limits = limits
        n = limits.n_dof
        self._otg = Ruckig(n)
        self._input = InputParameter(n)
        self._input.max_velocity = limits.max_velocity.tolist()
        self._input.max_acceleration = limits.max_acceleration.tolist()
        self._input.max_jerk = limits.max_jerk.tolist()
        self._zero = np.zeros(n)
        # Bounds of the stacked (q0, qd0, qdd0, q1, qd1) rows, for one comparison on the hot path.
        v, a = limits.max_velocity, limits.max_acceleration
        self._stack_lo = np.array((limits.lower, -v, -a, limits.lower, -v))
        self._stack_hi = np.array((limits.upper, v, a, limits.upper, v))
        self._lower_list: list[float] = limits.lower.tolist()
        self._upper_list: list[float] = limits.upper.tolist()

    def _check_position(self, q: NDArray[np.float64], what: str) -> None:
        lim = self.limits
        for i in range(lim.n_dof):
            if not lim.lower[i] <= q[i] <= lim.upper[i]:
                raise JointLimitError(lim.names[i], float(q[i]), float(lim.lower[i]), float(lim.upper[i]), what)

    def _check_derivative(self, v: NDArray[np.float64], bound: NDArray[np.float64], what: str) -> None:
        for i in range(self.limits.n_dof):
            if abs(v[i]) > bound[i]:
                raise InvalidInput(
                    f"{what}[{i}] ({self.limits.names[i]}) = {v[i]:.6g} exceeds its limit +-{bound[i]:.6g}"
                )

    def segment(
        self, start: JointState, target: ArrayLike, target_velocity: ArrayLike | None = None,
        check_extrema: bool = True,
    ) -> Trajectory:
        """One time-optimal jerk-limited segment from `start` to `target` (at rest unless told otherwise).

        Raises `JointLimitError` if the segment would pass outside a position limit (possible only when
        it starts or ends moving; not checked with ``check_extrema=False``, for callers that check the
        whole path with `check_path`), `InvalidInput` for malformed or out-of-limit states.
        """
        n = self.limits.n_dof
        v1_in = self._zero if target_velocity is None else target_velocity
        try:  # one stacked check on the hot path; on failure, the per-argument checks name the culprit
            X = np.array((start.q, start.qd, start.qdd, target, v1_in), dtype=np.float64)
            ok = X.shape == (5, n) and bool(np.isfinite(X).all())
        except (TypeError, ValueError):
            ok = False
        if not ok:
            for value, name in ((start.q, "start.q"), (start.qd, "start.qd"), (start.qdd, "start.qdd"),
                                (target, "target"), (v1_in, "target_velocity")):
                as_vector(value, n, name)
            raise InvalidInput("segment arguments are malformed")  # unreachable: as_vector raised
        q0, v0, a0, q1, v1 = X
        if not ((X >= self._stack_lo) & (X <= self._stack_hi)).all():
            self._check_position(q0, "trajectory start")
            self._check_position(q1, "trajectory target")
            self._check_derivative(v0, self.limits.max_velocity, "start.qd")
            self._check_derivative(a0, self.limits.max_acceleration, "start.qdd")
            self._check_derivative(v1, self.limits.max_velocity, "target_velocity")

        inp = self._input
        inp.current_position = q0.tolist()
        inp.current_velocity = v0.tolist()
        inp.current_acceleration = a0.tolist()
        inp.target_position = q1.tolist()
        inp.target_velocity = v1.tolist()
        inp.target_acceleration = self._zero.tolist()
        traj = Trajectory(n)
        try:
            result = self._otg.calculate(inp, traj)
        except RuckigError as exc:
            raise TrajectoryError(f"Ruckig rejected the segment: {exc}") from exc
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryError(f"Ruckig returned {result.name} for the segment")
        if not check_extrema:
            return traj
        for i, (ext, lo, hi) in enumerate(zip(traj.position_extrema, self._lower_list, self._upper_list,
                                              strict=True)):
            if ext.min < lo or ext.max > hi:
                bad = ext.min if ext.min < lo else ext.max
                raise JointLimitError(self.limits.names[i], bad, lo, hi, "overshoot inside segment")
        return traj

    def through_waypoints(self, waypoints: ArrayLike) -> JointTrajectory:
        """Rest-to-rest segments through the rows of `waypoints` (k >= 2, n): a stop at each waypoint."""
        W = np.asarray(waypoints, dtype=np.float64)
        if W.ndim != 2 or W.shape[1] != self.limits.n_dof or W.shape[0] < 2:
            raise InvalidInput(f"waypoints must have shape (k >= 2, {self.limits.n_dof}), got {W.shape}")
        for k, w in enumerate(W):
            if not np.isfinite(w).all():
                raise InvalidInput(f"waypoint {k} is not finite: {w.tolist()}")
            self._check_position(w, f"waypoint {k}")
        rest = self._zero
        segments = [self.segment(JointState(W[k], rest, rest), W[k + 1]) for k in range(W.shape[0] - 1)]
        return JointTrajectory(segments, self.limits)


def plan_move(planner: TrajectoryPlanner, start: JointState, goal: ArrayLike,
              min_duration_s: float = 0.0) -> JointTrajectory:
    """One segment from `start` to `goal` (at rest), its extrema not checked (`check_path` does that).

    If the time-optimal segment is shorter than `min_duration_s` and starts at rest, it is the same path
    time-scaled to that duration (the limits v, a, j scaled by s, s^2, s^3, s = duration / min_duration_s).
    """
    seg = planner.segment(start, goal, check_extrema=False)
    limits = planner.limits
    if seg.duration < min_duration_s and bool(np.all(np.abs(start.qd) < 1e-9)):  # from rest: exact scaling
        k = seg.duration / min_duration_s
        limits = dataclasses.replace(limits, max_velocity=limits.max_velocity * k,
                                     max_acceleration=limits.max_acceleration * k**2,
                                     max_jerk=limits.max_jerk * k**3)
        seg = TrajectoryPlanner(limits).segment(start, goal, check_extrema=False)
    return JointTrajectory([seg], limits)


def check_path(traj: JointTrajectory, rules: CommandRules, rate_hz: float, path: str = "planned") -> TrajectorySamples:
    """Check every sample `traj` will stream before it starts; return those samples.

    The samples are every ``1 / rate_hz`` s from 0 and the end (what a control loop at `rate_hz` plays),
    and each DoF's position extrema (Ruckig's: a limit crossed between two samples is found too). Raises
    `PathOutsideLimits` at the earliest sample that breaks a rule, naming the rule, the joint or quantity,
    the value, the limit and the sample time.
    """
    s = traj.sample(rate_hz)
    ext = traj.sample_at(traj.extremum_times())
    t = np.concatenate((s.t, ext.t))
    order = np.argsort(t, kind="stable")
    hit = rules.first_violation_batch(np.concatenate((s.q, ext.q))[order], np.concatenate((s.qd, ext.qd))[order],
                                      np.concatenate((s.qdd, ext.qdd))[order])
    if hit is not None:
        i, v = hit
        raise PathOutsideLimits(path, v.rule, v.quantity, v.value, v.lower, v.upper, v.limit,
                                float(t[order[i]]), traj.duration)
    return s


class CheckedPaths:
    """Planned motion that keeps the command rules: `plan_move`, then `check_path` at `rate_hz` (the task's)."""

    def __init__(self, planner: TrajectoryPlanner, rules: CommandRules, rate_hz: float) -> None:
        if rules.limits.names != planner.limits.names:
            raise InvalidInput(f"rules for {rules.limits.names}, planner for {planner.limits.names}")
        self.planner = planner
        self.rules = rules
        self.rate_hz = rate_hz

    def plan(self, start: JointState, goal: ArrayLike, path: str, min_duration_s: float = 0.0) -> JointTrajectory:
        """A path from `start` to `goal` at rest, at least `min_duration_s` long, every sample checked.

        Raises `PathOutsideLimits` if a sample breaks a rule (and what `TrajectoryPlanner.segment` raises)."""
        traj = plan_move(self.planner, start, goal, min_duration_s)
        check_path(traj, self.rules, self.rate_hz, path)
        return traj
