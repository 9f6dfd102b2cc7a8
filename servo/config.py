"""Servo configuration: typed, range-checked values with their sources.

Experiments build these from YAML (`configs/servo.yaml`) through `experiments.config.build`; the
``range`` metadata is what that builder checks. Direct construction checks the same ranges.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from planner.errors import ConfigError


def check_ranges(obj: object, prefix: str) -> None:
    """Raise `ConfigError` for any numeric field of dataclass `obj` outside its ``range`` metadata."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        lo, hi = f.metadata.get("range", (-math.inf, math.inf))
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, int | float) and not isinstance(v, bool) and not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"{prefix}{f.name}", value, f"finite values in [{lo}, {hi}]")


@dataclass(frozen=True)
class SafetyConfig:
    """Hard limits every command keeps, on top of the PSM's joint limits and RCM insertion rule."""

    # Fraction of the dVRK joint velocity limits the servo may use. 0.5: the paper's approach is not
    # time-critical (8 s task), and half speed leaves the low-level PID margin within its 20 deg error
    # tolerance (psm.md).
    velocity_scale: float = field(default=0.5, metadata={"range": (1e-3, 1.0)})
    # Half-angle of the cone about the port axis (-z of /rc) that the shaft must stay in [rad].
    # Our choice: 60 deg keeps combined yaw+pitch excursions inside the individual limits (53 deg pitch)
    # and the shaft away from the port's edge; no dVRK value exists.
    cone_half_angle_rad: float = field(default=1.0471975511965976, metadata={"range": (0.01, 1.55)})
    # Tool-tip workspace box in /rc [m]. It contains every position of the paper's Table I
    # (x -108..4 mm, y -8..14 mm, z -164..-136 mm) with >= 40 mm margin, and the 25 mm follow offset.
    workspace_lower_rc: tuple[float, ...] = field(default=(-0.15, -0.10, -0.22), metadata={"range": (-1.0, 1.0)})
    workspace_upper_rc: tuple[float, ...] = field(default=(0.10, 0.10, -0.06), metadata={"range": (-1.0, 1.0)})

    def __post_init__(self) -> None:
        check_ranges(self, "safety.")
        for name in ("workspace_lower_rc", "workspace_upper_rc"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"safety.{name}", getattr(self, name), "3 numbers [m]")
        if any(lo >= hi for lo, hi in zip(self.workspace_lower_rc, self.workspace_upper_rc, strict=True)):
            raise ConfigError("safety.workspace_upper_rc", self.workspace_upper_rc, "each > workspace_lower_rc")


@dataclass(frozen=True)
class MPCConfig:
    """The joint-velocity MPC. Weights act on squared residuals in SI units (m, rad, rad/s)."""

    horizon: int = field(default=10, metadata={"range": (1, 50)})
    # Length of prediction steps 2..N, in control periods (the first step is always one period). 20: at
    # 1 kHz the 10-step horizon then looks 0.18 s ahead, about the time to brake from the servo's speed
    # at the acceleration limit, so the MPC anticipates joint, cone and workspace limits instead of the
    # safety filter stopping it abruptly. 1 gives a horizon entirely at the control rate (10 ms ahead).
    prediction_periods: int = field(default=20, metadata={"range": (1, 100)})
    # Time constant of the reference error decay the MPC tracks [s]: the same nominal bandwidth as the
    # DLS law's gain 1/time_constant, so the ablation compares constraint handling, not tuning.
    time_constant_s: float = field(default=0.2, metadata={"range": (1e-3, 10.0)})
    # Weights of the integral-form running cost (per second of horizon), on squared SI residuals:
    # tip velocity error [m/s], angular velocity error [rad/s], joint velocity, joint acceleration.
    w_position: float = field(default=1e4, metadata={"range": (0.0, 1e12)})
    w_orientation: float = field(default=1e2, metadata={"range": (0.0, 1e12)})  # 0.1 rad/s ~ 1 cm/s
    # Damps motion that does not move the tip (the wrist's null space when only position is tracked):
    # its decay time is ~sqrt(w_acceleration / w_velocity) = 0.3 s; 1e-4 let the wrist drift for ~30 s
    # into its limit. The bias on tracking is ~1 % (w_velocity / (w_position |Jp|^2)).
    w_velocity: float = field(default=1.0, metadata={"range": (0.0, 1e12)})
    # On |du/dt|^2 [(rad/s^2)^2]: 0.1 keeps OSQP's active set small (few fallbacks) while converging as
    # fast as DLS; 0.01 left 4 % of transient steps to the fallback, 1.0 slowed nothing but smoothness.
    w_acceleration: float = field(default=0.1, metadata={"range": (0.0, 1e12)})
    # The plan must end at rest (recursive feasibility near limits the horizon cannot otherwise see).
    terminal_rest: bool = True
    # Tightening of the linearised rows inside the safety filter's hard limits: 0.1 mm and 1e-4 in the
    # cone's cosine (~0.01 deg at 60 deg) exceed the linearisation error of one step by orders of magnitude.
    workspace_margin_m: float = field(default=1e-4, metadata={"range": (0.0, 0.01)})
    cone_margin: float = field(default=1e-4, metadata={"range": (0.0, 0.1)})
    # OSQP: warm-started, so few iterations; check_termination every 5 (default 25 forces >= 25 iterations,
    # stack.md). The QP's rows are scaled (MPCProblem) so that the tolerance 1e-3 is 1e-3 of each joint's
    # velocity limit (the filter's trim size) and 1e-5 m on the tip box. A velocity error of 1e-3 v_max
    # held for one 1 ms period moves a joint <= 1e-5 rad, and it is not integrated (each solve restarts
    # from the new setpoint and the measured tip error), so the closed loop still converges to < 1e-5 m.
    # On the bench's closed loop (3 seeds x 3000 steps) 1e-4 took 35-50 iterations median and sent
    # 0.2-2.7 % of the steps to the fallback; 1e-3 takes 5-10 and none.
    eps_abs: float = field(default=1e-3, metadata={"range": (1e-12, 1.0)})
    eps_rel: float = field(default=1e-3, metadata={"range": (1e-12, 1.0)})
    max_iter: int = field(default=400, metadata={"range": (1, 100_000)})
    cold_start_max_iter: int = field(default=4000, metadata={"range": (1, 1_000_000)})  # first solve after reset
    check_termination: int = field(default=5, metadata={"range": (1, 1000)})
    # OSQP's Ruiz equilibration passes, redone on every matrix update. 0: the QP's rows and cost are
    # already scaled by their physical sizes (MPCProblem), and on the bench's closed loop the default 10
    # passes cost 0.05 ms a step and made ADMM slower (fallbacks 0.3-0.8 % of steps, none with 0).
    scaling: int = field(default=0, metadata={"range": (0, 100)})
    # Polishing re-solves the active set exactly. Off: the QP's rows are scaled so that eps is a share of
    # each joint's velocity limit (the filter's trim size) and 1e-5 m on the tip box, so ADMM alone keeps
    # the MPC's commands inside the limits; polishing cost ~0.1 ms a step (a second factorisation), the
    # largest single item once warm-started ADMM needed ~5 iterations, for no fewer fallbacks.
    polishing: bool = False

    def __post_init__(self) -> None:
        check_ranges(self, "mpc.")


@dataclass(frozen=True)
class DLSConfig:
    """The paper's eq. (3) as a velocity law: qd = J^T (J J^T + lambda^2 I)^-1 e / time_constant."""

    # Damping [m/rad]: the order of the wrist link (9.1 mm) would be too soft; 5e-3 keeps full gain where
    # the smallest singular value >> 5e-3 and bounds qd near singularities (Buss 2004).
    damping: float = field(default=5e-3, metadata={"range": (1e-9, 1.0)})
    time_constant_s: float = field(default=0.2, metadata={"range": (1e-3, 10.0)})

    def __post_init__(self) -> None:
        check_ranges(self, "dls.")


@dataclass(frozen=True)
class ServoConfig:
    # The dVRK teleoperation loop rate (psm.md); the MPC must fit in the 1 ms period.
    control_rate_hz: float = field(default=1000.0, metadata={"range": (10.0, 10_000.0)})
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    dls: DLSConfig = field(default_factory=DLSConfig)

    def __post_init__(self) -> None:
        check_ranges(self, "")

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate_hz
