"""The narrow handles the parts of the simulated bench take, instead of the whole `SimWorld`.

`SimWorld` (the composition root, `sim_bridge.world`) builds the env and then hands each part only what it
uses: the MuJoCo model and data (`MjHandles`), the indices the env resolved by name (`BenchIds`), a
read-only view of sim time (`SimTime`), the lazy kinematics refresh (`KinematicsSync`), and the config
values, PSM params and reality gap as plain values. Nothing here imports another part of `sim_bridge`, so
no part needs `sim_bridge.world`, not even for type checking (tests/sim_bridge/test_handles.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class MjHandles:
    """The compiled model and the live state of one env. Stable across `env.reset` (MuJoCo resets the same
    `MjData` in place); a hard reset builds new ones (`PsmNeedleEnv.mj`)."""

    model: mujoco.MjModel
    data: mujoco.MjData


@dataclass(frozen=True, eq=False)
class BenchIds:
    """MuJoCo ids and addresses the bench resolved by name once (`PsmNeedleEnv`), in the joint order of the
    kinematic config; arrays are read-only."""

    arm_qpos_adr: IntArray
    arm_dof_adr: IntArray
    arm_ctrl: IntArray  # the arm's position servos
    jaw_qpos_adr: IntArray  # the two blade joints; jaw angle = their sum [rad]
    jaw_dof_adr: IntArray
    jaw_ctrl: int  # the jaw tendon's position servo
    servo_kp: NDArray[np.float64]  # arm servos then the jaw servo: force = kp (ctrl - q) - kv qdot
    servo_kv: NDArray[np.float64]
    tip_site: int  # the tool-tip frame (jaw pivot), `T_rc_tip`
    grip_site: int  # the middle of the jaws (robosuite's gripper `grip_site`)
    rcm_body: int
    needle_body: int
    needle_qpos_adr: int  # the needle's free joint: position (3) then quaternion wxyz (4)
    needle_dof_adr: int
    needle_geoms: frozenset[int]
    jaw_geoms: tuple[int, int]  # blade a, blade b (the collision pads)
    grasper_body: int
    weld_id: int  # the assistant's hold
    # The link body holding each of the kinematic config's `tool_features`, in its order (ground truth of
    # the bands, drawn or not: `sim_bridge.ground_truth.GroundTruth.tool_feature_points_world`).
    tool_feature_bodies: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("arm_qpos_adr", "arm_dof_adr", "arm_ctrl", "jaw_qpos_adr", "jaw_dof_adr", "servo_kp",
                     "servo_kv"):
            getattr(self, name).setflags(write=False)


class SimTime(Protocol):
    """Sim time as a part may read it: whole control ticks of `period` [s]. Only `SimWorld` advances it."""

    @property
    def period(self) -> float: ...

    @property
    def tick_index(self) -> int: ...

    def now(self) -> float:
        """Sim time [s] = tick_index x period (exact, no accumulated sum)."""
        ...


class TickCounter:
    """The `SimTime` that `SimWorld` owns and advances (`advance`, `reset`)."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.tick_index = 0

    def now(self) -> float:
        return self.tick_index * self.period

    def advance(self) -> None:
        self.tick_index += 1

    def reset(self) -> None:
        self.tick_index = 0


class KinematicsSync:
    """Body and site poses of the current qpos, refreshed at most once per control tick.

    After ``mj_step`` MuJoCo's poses lag the state by one physics step; `sync` runs ``mj_kinematics`` only
    when the tick has advanced since the last refresh (ground truth and the camera share one refresh).
    """

    def __init__(self, mj: MjHandles, clock: SimTime) -> None:
        self._mj = mj
        self._clock = clock
        self._tick = clock.tick_index

    def sync(self) -> None:
        tick = self._clock.tick_index
        if self._tick != tick:
            mujoco.mj_kinematics(self._mj.model, self._mj.data)
            self._tick = tick

    def mark_synced(self) -> None:
        """The poses are current now (e.g. right after a reset's ``mj_forward``)."""
        self._tick = self._clock.tick_index
