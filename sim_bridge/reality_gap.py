"""The reality gap of the simulated robot: its TRUE joint positions differ from what its encoders report.

``q_true = q_measured + offset`` for every joint, except the insertion: ``q_true = scale * q_measured +
offset``. The MuJoCo chain is the nominal kinematics (so ``FK(q_true)`` is the true tip) and the arm
interface reports ``q_measured``; with a zero gap both are the same. Ground truth keeps ``q_true``.
This is the rigid part of every preset; the non-rigid parts (backlash, a servo that stops short, grip
deflection, sag, random offsets) are `sim_bridge.gap_model.GapDynamics`, which `SimArm` adds when
`config` has any (docs/reality-gap.md, "Presets").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.psm_params import JointType, PSMParams
from sim_bridge.config import RealityGap


@dataclass(frozen=True)
class JointGap:
    offsets: NDArray[np.float64]  # [rad, m]
    scales: NDArray[np.float64]  # [-] 1 except the insertion
    config: RealityGap | None = None  # the whole gap, for `SimArm`'s non-rigid parts

    @classmethod
    def from_config(cls, gap: RealityGap, params: PSMParams) -> JointGap:
        scales = np.array([gap.insertion_scale if j.type is JointType.PRISMATIC else 1.0 for j in params.joints])
        offsets = np.array(gap.joint_offsets, dtype=np.float64)
        offsets.setflags(write=False)
        scales.setflags(write=False)
        return cls(offsets, scales, gap)

    def to_true(self, q_measured: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.scales * q_measured + self.offsets

    def to_measured(self, q_true: NDArray[np.float64]) -> NDArray[np.float64]:
        return (q_true - self.offsets) / self.scales

    def velocity_to_true(self, v_measured: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.scales * v_measured
