"""The last centimetre (issue 15; docs/tool-feedback.md): at the grasp pose, with the jaws open around the
needle, the grasp is moved by the change of the needle-to-tool relative pose seen since it was planned.

The grasp was planned as a pose of the tool relative to the needle, ``T_needle_tip = inv(T_rc_needle_plan)
@ FK(q_plan)``. With tool feedback the needle's estimate is mapped through the calibration corrected by the
tool's bands seen in the same images, at this very configuration, so ``T_rc_needle_now`` is where nominal FK
must go for the true tool to meet the true needle: the new target is ``T_rc_needle_now @ T_needle_tip``.
Each correction is a look-and-move step of a position-based servo on the relative pose (Hutchinson, Hager
and Corke 1996: "static look-and-move"); the task repeats it until a step is small (`servo.task`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.frames import inverse, rotation_angle
from planner.ik import analytic_ik
from planner.kinematics import PSM

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GraspCorrection:
    """The corrected grasp joints `q` (6,) [rad, m], and how far the tip moves: `shift_m` [m], `angle_rad`."""

    q: Array
    shift_m: float
    angle_rad: float


def correct_grasp(psm: PSM, T_rc_needle_plan: Array, q_plan: Array, T_rc_needle_now: Array,
                  q_now: Array) -> GraspCorrection:
    """The grasp `q_plan` planned on ``T_rc_needle_plan`` moved with the needle's newest estimate
    ``T_rc_needle_now`` (module docstring), from the joints `q_now` (the roll alias nearest them).

    Raises:
        planner.errors.Unreachable: the moved grasp has no IK solution within the joint and RCM limits.
    """
    T_needle_tip = inverse(T_rc_needle_plan) @ psm.fk(q_plan)
    T_target = T_rc_needle_now @ T_needle_tip
    q = analytic_ik(psm, T_target, q_ref=q_now)
    T_now = psm.fk(q_now)
    return GraspCorrection(q, float(np.linalg.norm(T_target[:3, 3] - T_now[:3, 3])),
                           rotation_angle(T_target[:3, :3] @ T_now[:3, :3].T))
