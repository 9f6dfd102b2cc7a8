"""Value objects that cross the servo's boundary: what to track, and what was commanded."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.checks import as_transform, as_vector
from planner.errors import InvalidInput


@dataclass(frozen=True)
class ServoTarget:
    """A tool-tip goal in /rc: position [m], and optionally a rotation to track.

    Build with `ServoTarget.position(p)` or `ServoTarget.pose(T)`; both reject NaN and bad shapes.
    `moving(v, w)` adds the goal's velocity `v_rc` [m/s] and angular velocity `w_rc` [rad/s], both in /rc
    (issue 16): the MPC tracks the goal's constant-velocity prediction over its horizon with them (`w_rc`
    only when the goal has a rotation); the DLS law ignores both and reacts to the error.
    """

    p_rc: NDArray[np.float64]
    R_rc: NDArray[np.float64] | None = None
    v_rc: NDArray[np.float64] | None = None
    w_rc: NDArray[np.float64] | None = None

    def moving(self, v_rc: ArrayLike, w_rc: ArrayLike | None = None) -> ServoTarget:
        """This goal, moving at `v_rc` [m/s] and turning at `w_rc` [rad/s] (None: not given), in /rc."""
        return ServoTarget(self.p_rc, self.R_rc, as_vector(v_rc, 3, "v_rc"),
                           None if w_rc is None else as_vector(w_rc, 3, "w_rc"))

    @classmethod
    def position(cls, p_rc: ArrayLike) -> ServoTarget:
        return cls(as_vector(p_rc, 3, "p_rc"))

    @classmethod
    def pose(cls, T_rc_goal: ArrayLike) -> ServoTarget:
        T = as_transform(T_rc_goal, "T_rc_goal")
        return cls(T[:3, 3].copy(), T[:3, :3].copy())

    def __post_init__(self) -> None:
        if self.p_rc.shape != (3,) or not np.isfinite(self.p_rc).all():
            raise InvalidInput(f"p_rc must be a finite (3,) vector, got {self.p_rc!r}")
        if self.v_rc is not None and (self.v_rc.shape != (3,) or not np.isfinite(self.v_rc).all()):
            raise InvalidInput(f"v_rc must be a finite (3,) vector [m/s], got {self.v_rc!r}")
        if self.w_rc is not None and (self.w_rc.shape != (3,) or not np.isfinite(self.w_rc).all()):
            raise InvalidInput(f"w_rc must be a finite (3,) vector [rad/s], got {self.w_rc!r}")


class CommandSource(StrEnum):
    MPC = "mpc"  # OSQP solved the MPC
    DLS = "dls"  # the DLS law (as the chosen controller)
    DLS_FALLBACK = "dls_fallback"  # the MPC failed this step; the DLS command was used
    HOLD = "hold"  # no valid command could be computed: hold the last setpoint


@dataclass(frozen=True)
class ServoCommand:
    """One control step's output: the joint setpoint to stream (``servo_jp``) and how it was made.

    Attributes:
        q: joint setpoint (6,) [rad, m], always inside the joint and RCM limits.
        qd: its velocity (q - previous setpoint) / dt (6,) [rad/s, m/s], within the velocity limits.
        source: which law produced it.
        solver_status: OSQP's status text ('' for DLS).
        iterations: OSQP iterations (0 for DLS).
        solve_time_s: wall time of the solve [s].
        events: safety-filter interventions this step (e.g. 'clamp:velocity:outer_yaw').
        active_rows: limit rows of the MPC's QP (velocity, joint, cone, workspace; not the dynamics, the
            terminal rest nor the acceleration rows: `MPCProblem.limit_rows`) at a bound at its solution,
            within `servo.mpc.ACTIVE_TOL_EPS` x eps_abs (0 for DLS).
    """

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    source: CommandSource
    solver_status: str = ""
    iterations: int = 0
    solve_time_s: float = 0.0
    events: tuple[str, ...] = field(default_factory=tuple)
    active_rows: int = 0
