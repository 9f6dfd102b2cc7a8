"""Servo configuration: typed, range-checked values with their sources.

Experiments build these from the ``servo:`` section of a trial config (`experiments.config.build`);
direct construction checks the same ranges (`planner.schema`), naming the key relative to the object.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from planner.errors import ConfigError
from planner.schema import Bool, Float, Int, config_dataclass

WorkspaceBound = Annotated[Float, Field(ge=-1.0, le=1.0)]
Vec3 = tuple[WorkspaceBound, WorkspaceBound, WorkspaceBound]  # [m] in /rc
Weight = Annotated[Float, Field(ge=0.0, le=1e12)]
Tolerance = Annotated[Float, Field(ge=1e-12, le=1.0)]
TimeConstant = Annotated[Float, Field(ge=1e-3, le=10.0)]


@config_dataclass
class SafetyConfig:
    """Hard limits every command keeps, on top of the PSM's joint limits and RCM insertion rule."""

    # Fraction of the dVRK joint velocity limits the servo may use. 0.5: the paper's approach is not
    # time-critical (8 s task), and half speed leaves the low-level PID margin within its 20 deg error
    # tolerance (docs/psm.md).
    velocity_scale: Float = Field(0.5, ge=1e-3, le=1.0)
    # Half-angle of the cone about the port axis (-z of /rc) that the shaft must stay in [rad].
    # Our choice: 60 deg keeps combined yaw+pitch excursions inside the individual limits (53 deg pitch)
    # and the shaft away from the port's edge; no dVRK value exists.
    cone_half_angle_rad: Float = Field(1.0471975511965976, ge=0.01, le=1.55)
    # Tool-tip workspace box in /rc [m]. It contains every position of the paper's Table I
    # (x -108..4 mm, y -8..14 mm, z -164..-136 mm) with >= 40 mm margin, and the 25 mm follow offset.
    workspace_lower_rc: Vec3 = (-0.15, -0.10, -0.22)
    workspace_upper_rc: Vec3 = (0.10, 0.10, -0.06)

    def __post_init__(self) -> None:
        if any(lo >= hi for lo, hi in zip(self.workspace_lower_rc, self.workspace_upper_rc, strict=True)):
            raise ConfigError("workspace_upper_rc", self.workspace_upper_rc, "each > workspace_lower_rc")


@config_dataclass
class MPCConfig:
    """The joint-velocity MPC. Weights act on squared residuals in SI units (m, rad, rad/s)."""

    horizon: Int = Field(10, ge=1, le=50)
    # Length of prediction steps 2..N, in control periods (the first step is always one period). 20: at
    # 1 kHz the 10-step horizon then looks 0.18 s ahead, about the time to brake from the servo's speed
    # at the acceleration limit, so the MPC anticipates joint, cone and workspace limits instead of the
    # safety filter stopping it abruptly. 1 gives a horizon entirely at the control rate (10 ms ahead).
    prediction_periods: Int = Field(20, ge=1, le=100)
    # Time constant of the reference error decay the MPC tracks [s]: the same nominal bandwidth as the
    # DLS law's gain 1/time_constant, so the ablation compares constraint handling, not tuning.
    time_constant_s: TimeConstant = 0.2
    # Weights of the integral-form running cost (per second of horizon), on squared SI residuals:
    # tip velocity error [m/s], angular velocity error [rad/s], joint velocity, joint acceleration.
    w_position: Weight = 1e4
    w_orientation: Weight = 1e2  # 0.1 rad/s ~ 1 cm/s
    # Damps motion that does not move the tip (the wrist's null space when only position is tracked):
    # its decay time is ~sqrt(w_acceleration / w_velocity) = 0.3 s; 1e-4 let the wrist drift for ~30 s
    # into its limit. The bias on tracking is ~1 % (w_velocity / (w_position |Jp|^2)).
    w_velocity: Weight = 1.0
    # On |du/dt|^2 [(rad/s^2)^2]: 0.1 keeps OSQP's active set small (few fallbacks) while converging as
    # fast as DLS; 0.01 left 4 % of transient steps to the fallback, 1.0 slowed nothing but smoothness.
    w_acceleration: Weight = 0.1
    # The plan must end at rest (recursive feasibility near limits the horizon cannot otherwise see).
    terminal_rest: Bool = True
    # Tightening of the linearised rows inside the safety filter's hard limits: 0.1 mm and 1e-4 in the
    # cone's cosine (~0.01 deg at 60 deg) exceed the linearisation error of one step by orders of magnitude.
    workspace_margin_m: Float = Field(1e-4, ge=0.0, le=0.01)
    cone_margin: Float = Field(1e-4, ge=0.0, le=0.1)
    # OSQP: warm-started, so few iterations; check_termination every 5 (default 25 forces >= 25 iterations,
    # docs/stack.md). The QP's rows are scaled (MPCProblem) so that the tolerance 1e-3 is 1e-3 of each joint's
    # velocity limit (the filter's trim size) and 1e-5 m on the tip box. A velocity error of 1e-3 v_max
    # held for one 1 ms period moves a joint <= 1e-5 rad, and it is not integrated (each solve restarts
    # from the new setpoint and the measured tip error), so the closed loop still converges to < 1e-5 m.
    # On the bench's closed loop (3 seeds x 3000 steps) 1e-4 took 35-50 iterations median and sent
    # 0.2-2.7 % of the steps to the fallback; 1e-3 takes 5-10 and none.
    eps_abs: Tolerance = 1e-3
    eps_rel: Tolerance = 1e-3
    max_iter: Int = Field(400, ge=1, le=100_000)
    cold_start_max_iter: Int = Field(4000, ge=1, le=1_000_000)  # first solve after reset
    check_termination: Int = Field(5, ge=1, le=1000)
    # OSQP's Ruiz equilibration passes, redone on every matrix update. 0: the QP's rows and cost are
    # already scaled by their physical sizes (MPCProblem), and on the bench's closed loop the default 10
    # passes cost 0.05 ms a step and made ADMM slower (fallbacks 0.3-0.8 % of steps, none with 0).
    scaling: Int = Field(0, ge=0, le=100)
    # Polishing re-solves the active set exactly. Off: the QP's rows are scaled so that eps is a share of
    # each joint's velocity limit (the filter's trim size) and 1e-5 m on the tip box, so ADMM alone keeps
    # the MPC's commands inside the limits; polishing cost ~0.1 ms a step (a second factorisation), the
    # largest single item once warm-started ADMM needed ~5 iterations, for no fewer fallbacks.
    polishing: Bool = False
    # Jerk-bounded setpoints (issue 16, servo.jerk): None = off (today's commands, bit for bit); s > 0 passes
    # every proposal (the solve's, the fallback's, the hold's) through a rate limiter that keeps the joint
    # jerk within s x the PSM's max_jerk (configs/psm_lnd400006.yaml: max_acceleration / 0.1 s).
    # 0.1 .. 100: below a tenth of the chosen limit no move settles within seconds; above 100x it does nothing.
    jerk_limit_scale: Float | None = Field(None, ge=0.1, le=100.0)
    # With jerk_limit_scale: a limited command is streamed only if the arm could still stop from it, at the
    # jerk limit, inside the filter's joint limits, cone and box; else those joints brake at the jerk limit
    # (servo.stop_guard), so the filter's one-tick cuts need not act. Off: as before.
    stop_guard: Bool = True


@config_dataclass
class DLSConfig:
    """The paper's eq. (3) as a velocity law: qd = J^T (J J^T + lambda^2 I)^-1 e / time_constant."""

    # Damping [m/rad]: the order of the wrist link (9.1 mm) would be too soft; 5e-3 keeps full gain where
    # the smallest singular value >> 5e-3 and bounds qd near singularities (Buss 2004).
    damping: Float = Field(5e-3, ge=1e-9, le=1.0)
    time_constant_s: TimeConstant = 0.2


@config_dataclass
class ServoConfig:
    # The dVRK teleoperation loop rate (docs/psm.md); the MPC must fit in the 1 ms period.
    control_rate_hz: Float = Field(1000.0, ge=10.0, le=10_000.0)
    # Tool feedback (issue 15, docs/tool-feedback.md): the trial's loop corrects the calibration from the
    # tool's bands seen in the images (experiments/trial/tool_feedback.py); the laws here are unchanged.
    # Needs the sim's arm.tool_bands and the estimation config's `tool` section.
    tool_feedback: Bool = False
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    mpc: MPCConfig = Field(default_factory=MPCConfig)
    dls: DLSConfig = Field(default_factory=DLSConfig)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate_hz
