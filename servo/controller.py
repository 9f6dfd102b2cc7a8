"""The interface both control laws share: reset to a measured state, then one step per control tick.

A controller keeps its own setpoint (the last command) and plans from it, as the dVRK's low-level PID
tracks the setpoint; the safety filter keeps every setpoint inside the limits. `step` returns the next
``servo_jp`` setpoint.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.checks import as_vector
from planner.kinematics import PSM
from servo.config import ServoConfig
from servo.errors import ControllerNotReset
from servo.safety import FilterResult, SafetyFilter
from servo.types import CommandSource, ServoCommand, ServoTarget


class Proposal:
    """A law's raw output before the safety filter."""

    __slots__ = ("active_rows", "iterations", "qd", "solver_status", "source")

    def __init__(self, qd: NDArray[np.float64], source: CommandSource, solver_status: str = "",
                 iterations: int = 0, active_rows: int = 0) -> None:
        self.qd = qd
        self.source = source
        self.solver_status = solver_status
        self.iterations = iterations
        self.active_rows = active_rows


class Controller(ABC):
    name: str

    def __init__(self, psm: PSM, config: ServoConfig) -> None:
        self.psm = psm
        self.config = config
        self.dt = config.dt
        self.safety = SafetyFilter(psm, config.safety, self.dt)
        self._q: NDArray[np.float64] | None = None
        self._qd = np.zeros(psm.n_joints)
        # The setpoint's acceleration (qd_new - qd_old) / dt after the filter [rad/s^2, m/s^2]: the MPC's
        # jerk rows start from it; 0 after a reset (a measured state carries no acceleration).
        self._qdd = np.zeros(psm.n_joints)

    @property
    def setpoint(self) -> NDArray[np.float64]:
        if self._q is None:
            raise ControllerNotReset(f"{self.name} controller: call reset(q_measured) first")
        return self._q.copy()

    @property
    def setpoint_velocity(self) -> NDArray[np.float64]:
        return self._qd.copy()

    def reset(self, q_measured: ArrayLike, qd_measured: ArrayLike | None = None) -> None:
        """Start from a measured state; raises `StateOutsideLimits` if no safe command can follow it."""
        q = as_vector(q_measured, self.psm.n_joints, "q_measured").copy()
        qd = np.zeros(self.psm.n_joints) if qd_measured is None else as_vector(
            qd_measured, self.psm.n_joints, "qd_measured").copy()
        self.safety.check_state(q, qd)
        self._q, self._qd = q, qd
        self._qdd = np.zeros(self.psm.n_joints)
        self._on_reset()

    def _on_reset(self) -> None:  # noqa: B027 - optional hook
        """Hook for laws that keep solver state (warm starts)."""

    def step(self, target: ServoTarget) -> ServoCommand:
        """The next setpoint toward `target`, inside every limit (see `servo.safety`)."""
        if self._q is None:
            raise ControllerNotReset(f"{self.name} controller: call reset(q_measured) first")
        t0 = time.perf_counter()
        proposal = self._propose(self._q, self._qd, target)
        solve_time = time.perf_counter() - t0
        out = self._advance(proposal.qd)
        return ServoCommand(q=out.q.copy(), qd=out.qd.copy(), source=proposal.source,
                            solver_status=proposal.solver_status, iterations=proposal.iterations,
                            solve_time_s=solve_time, events=out.events, active_rows=proposal.active_rows)

    def _advance(self, qd_proposed: NDArray[np.float64]) -> FilterResult:
        """The filtered next setpoint; keeps it, its velocity and its acceleration."""
        assert self._q is not None
        out = self.safety.apply(self._q, self._qd, qd_proposed)
        self._qdd = (out.qd - self._qd) / self.dt
        self._q, self._qd = out.q, out.qd
        return out

    def brake(self) -> ServoCommand:
        """Decelerate to rest, then stay: the hold when there is no valid target.

        Nothing is extrapolated: the proposal is `_brake_velocity` (zero here, so the filter brakes at the
        acceleration limits; the jerk-bounded MPC ramps its deceleration instead), and the filter keeps
        every limit.
        """
        if self._q is None:
            raise ControllerNotReset(f"{self.name} controller: call reset(q_measured) first")
        out = self._advance(self._brake_velocity())
        return ServoCommand(q=out.q.copy(), qd=out.qd.copy(), source=CommandSource.HOLD, events=out.events)

    def _brake_velocity(self) -> NDArray[np.float64]:
        """The hold's proposal: rest (the filter turns it into braking at the acceleration limits)."""
        return np.zeros_like(self._qd)

    @abstractmethod
    def _propose(self, q: NDArray[np.float64], qd: NDArray[np.float64], target: ServoTarget) -> Proposal:
        """The law's joint velocity [rad/s, m/s] from setpoint (q, qd) toward `target`."""
