"""What the control loop may see of the world: the arm, its jaw, the stereo camera and the clock.

These are Protocols with CRTK names (docs/psm.md), so a ROS/dVRK adapter can replace the
simulator without touching servo/, planner/ or estimation/. Values are SI, joint order is the kinematic
config's, poses are ``T_rc_tip`` (the PSM base frame is the RCM). Ground truth is NOT part of these
interfaces (see `sim_bridge.ground_truth`, for scoring only).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class JointState:
    """CRTK ``*_js``: joint positions [rad, m], velocities [rad/s, m/s], efforts [N m, N] at time `t` [s]."""

    name: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    t: float


@dataclass(frozen=True)
class CartesianState:
    """CRTK ``measured_cp``: the tool-tip pose in the PSM base frame, ``T_rc_tip`` [m], at time `t` [s]."""

    T_rc_tip: NDArray[np.float64]
    t: float


@dataclass(frozen=True)
class StereoFrame:
    """One stereo pair: RGB uint8 images (H, W, 3) captured at `t` [s] (sim or wall clock); `index` counts
    captured frames, so a gap in `index` is a dropped frame."""

    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    t: float
    index: int


@runtime_checkable
class JawInterface(Protocol):
    """The PSM's jaw (CRTK ``jaw/*``): one angle [rad], below 0 squeezes."""

    def measured_js(self) -> JointState: ...

    def setpoint_js(self) -> JointState: ...

    def servo_jp(self, angle: float) -> None:
        """Direct set-point for this control tick; refuses (InvalidCommand) NaN or out-of-range values."""
        ...

    def move_jp(self, angle: float) -> None:
        """Trajectory to `angle` within the jaw's velocity/acceleration limits; `is_busy` while it runs."""
        ...

    def is_busy(self) -> bool: ...


@runtime_checkable
class ArmInterface(Protocol):
    """The PSM (CRTK names). `servo_jp` streams at the control rate; `move_jp` runs a whole trajectory."""

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def jaw(self) -> JawInterface: ...

    def measured_js(self) -> JointState: ...

    def setpoint_js(self) -> JointState: ...

    def measured_cp(self) -> CartesianState:
        """Nominal forward kinematics of the measured joints (what the dVRK reports)."""
        ...

    def servo_jp(self, q: ArrayLike) -> None:
        """Direct joint set-point [rad, m]; refuses NaN, wrong shape or out-of-limit values, never clamps."""
        ...

    def move_jp(self, q: ArrayLike) -> None: ...

    def is_busy(self) -> bool: ...


@runtime_checkable
class CameraInterface(Protocol):
    """The fixed stereo endoscope: the newest delivered stereo pair, produced at `rate` [Hz]."""

    @property
    def rate(self) -> float: ...

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        ...

    def latest(self) -> StereoFrame | None:
        """The newest frame delivered so far (None before the first)."""
        ...


@runtime_checkable
class ClockInterface(Protocol):
    """The control loop's time base: sim time in the simulator, wall time on the robot."""

    @property
    def period(self) -> float:
        """Control period [s]."""
        ...

    def now(self) -> float:
        """Current time [s]."""
        ...

    def tick(self) -> None:
        """Wait for the next control tick (the simulator advances physics by one period)."""
        ...
