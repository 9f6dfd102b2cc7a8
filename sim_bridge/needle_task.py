"""The task of `PsmNeedleEnv`'s robosuite face: pick the needle up from the assistant (docs/scoring.md).

Success, "needle held through a lift": the assistant has let go, both jaw blades touch the needle (the
held test of `sim_bridge.grasp_eval.in_both_jaws`), and the needle's origin is at least `lift_height`
above its start height (world z, against gravity). The env's assistant lets go once both blades have
touched the needle for `release_after_s` in a row, as the trial's assistant lets go when the task closes
its jaws (docs/architecture.md, VERIFY).

Reward, in robosuite's Lift convention (a success is worth `SUCCESS_REWARD` before scaling):
- sparse (default): `SUCCESS_REWARD` on success, else 0;
- shaped (``reward_shaping=True``): on success `SUCCESS_REWARD`, else a reach term
  ``1 - tanh(REACH_GAIN * d)`` with d [m] from the middle of the jaws (the gripper's grip site) to the
  grasp point (the wire's centre line at `grasp_fraction_from_tip`), plus `GRASP_REWARD` while both
  blades touch the needle;
- with a `reward_scale`, the reward is multiplied by ``reward_scale / SUCCESS_REWARD`` (so a success is
  worth `reward_scale`); with None, it is left unscaled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_bridge.contacts import jaw_needle_contacts
from sim_bridge.errors import InvalidEnvArgument
from sim_bridge.grasp_eval import in_both_jaws
from sim_bridge.handles import BenchIds, MjHandles
from sim_bridge.needle import NeedleGeometry

Array = NDArray[np.float64]

# [m] the needle's rise that counts as lifted: half the paper's 10 mm lift (the trial's VERIFY lifts 10 mm,
# docs/scoring.md), so a 10 mm lift passes with margin for the needle settling in the jaws.
LIFT_HEIGHT = 0.005
GRASP_FRACTION_FROM_TIP = 2.0 / 3.0  # [-] the paper: grasp the wire 2/3 of the way from the tip
RELEASE_AFTER_S = 0.2  # [s] both blades on the needle this long before the assistant lets go
REACH_GAIN = 30.0  # [1/m] reach reward 0.71 at 10 mm, 0.26 at 30 mm, 0.10 at 50 mm
GRASP_REWARD = 0.25  # robosuite Lift's grasping term
SUCCESS_REWARD = 2.25  # robosuite Lift's success reward (before scaling)


@dataclass(frozen=True)
class TaskSpec:
    """The task's settings; `check` raises `InvalidEnvArgument` naming a bad one."""

    grasp_fraction_from_tip: float = GRASP_FRACTION_FROM_TIP  # [-] 0 = needle tip, 1 = tail
    lift_height: float = LIFT_HEIGHT  # [m]
    release_after_s: float = RELEASE_AFTER_S  # [s]
    reward_shaping: bool = False
    reward_scale: float | None = 1.0

    def check(self) -> None:
        if not 0.0 <= self.grasp_fraction_from_tip <= 1.0:
            raise InvalidEnvArgument("grasp_fraction_from_tip", self.grasp_fraction_from_tip, "a number in [0, 1]")
        if not self.lift_height > 0.0:
            raise InvalidEnvArgument("lift_height", self.lift_height, "a height > 0 [m]")
        if not self.release_after_s >= 0.0:
            raise InvalidEnvArgument("release_after_s", self.release_after_s, "a duration >= 0 [s]")
        if self.reward_scale is not None and not self.reward_scale > 0.0:
            raise InvalidEnvArgument("reward_scale", self.reward_scale, "None or a number > 0")


@dataclass(frozen=True)
class TaskState:
    """One reading of the TRUE state the task needs."""

    grasp_point_world: Array  # [m]
    grip_to_grasp_point_world: Array  # [m] from the middle of the jaws to the grasp point
    contacts: tuple[int, int]  # needle contacts on blade a, blade b
    needle_rise: float  # [m] of the needle origin above its start (world z)
    assistant_holding: bool


def read_task_state(mj: MjHandles, ids: BenchIds, geometry: NeedleGeometry, spec: TaskSpec, needle_z0: float,
                    assistant_holding: bool) -> TaskState:
    """The task's state from the current MuJoCo poses (those of the last physics step, as robosuite's own
    observables read them)."""
    d = mj.data
    R_wn = d.xmat[ids.needle_body].reshape(3, 3)
    p_wn = d.xpos[ids.needle_body]
    grasp = R_wn @ geometry.point(spec.grasp_fraction_from_tip) + p_wn
    return TaskState(grasp, grasp - d.site_xpos[ids.grip_site], jaw_needle_contacts(d, ids),
                     float(p_wn[2] - needle_z0), assistant_holding)


def is_success(state: TaskState, spec: TaskSpec) -> bool:
    """Needle held through a lift (module docstring)."""
    return in_both_jaws(state.assistant_holding, *state.contacts) and state.needle_rise >= spec.lift_height


def task_reward(state: TaskState, spec: TaskSpec) -> float:
    """The reward of `state` (module docstring)."""
    if is_success(state, spec):
        r = SUCCESS_REWARD
    elif spec.reward_shaping:
        r = 1.0 - math.tanh(REACH_GAIN * float(np.linalg.norm(state.grip_to_grasp_point_world)))
        if state.contacts[0] > 0 and state.contacts[1] > 0:
            r += GRASP_REWARD
    else:
        r = 0.0
    return r if spec.reward_scale is None else r * spec.reward_scale / SUCCESS_REWARD


class ReleaseRule:
    """When the env's assistant lets go: after both blades touched the needle for `release_after_s` [s]
    of consecutive control steps."""

    def __init__(self, release_after_s: float, control_period: float) -> None:
        self._steps_needed = max(1, math.ceil(release_after_s / control_period - 1e-9))
        self._steps = 0

    def reset(self) -> None:
        self._steps = 0

    def update(self, contacts: tuple[int, int]) -> bool:
        """Count one control step; True once the assistant should let go."""
        self._steps = self._steps + 1 if contacts[0] > 0 and contacts[1] > 0 else 0
        return self._steps >= self._steps_needed
