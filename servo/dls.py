"""The paper's damped least squares, eq. (3), as a velocity law: the ablation baseline and the fallback.

``qd = J^T (J J^T + lambda^2 I)^-1 e / tau`` with ``e`` the tip position error (and the rotation error
when the target has an orientation) in /rc. Limits are enforced by scaling the whole vector to the
velocity limits, then by the safety filter's clamps.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from planner.frames import so3_log
from planner.kinematics import PSM
from servo.config import DLSConfig, ServoConfig
from servo.controller import Controller, Proposal
from servo.types import CommandSource, ServoTarget


def dls_velocity(J: NDArray[np.float64], e: NDArray[np.float64], damping: float, gain: float) -> NDArray[np.float64]:
    """eq. (3) times a gain: ``gain * J^T (J J^T + damping^2 I)^-1 e``."""
    JJt = J @ J.T
    JJt[np.diag_indices_from(JJt)] += damping * damping
    return gain * (J.T @ np.linalg.solve(JJt, e))


class DLSLaw:
    """The DLS velocity for a setpoint and a target, shared by `DLSController` and the MPC's fallback."""

    def __init__(self, psm: PSM, config: DLSConfig, v_max: NDArray[np.float64]) -> None:
        self.config = config
        self.v_max = v_max
        self._pin = psm.pinocchio

    def velocity(self, q: NDArray[np.float64], target: ServoTarget) -> NDArray[np.float64]:
        model, data, fid = self._pin.model, self._pin.data, self._pin.tip_frame_id
        J6 = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)  # also runs the FK
        pin.updateFramePlacement(model, data, fid)
        oMf = data.oMf[fid]
        e_p = target.p_rc - oMf.translation
        if target.R_rc is None:
            J, e = J6[:3], e_p
        else:
            J, e = J6, np.concatenate((e_p, so3_log(target.R_rc @ oMf.rotation.T)))
        qd = dls_velocity(J, e, self.config.damping, 1.0 / self.config.time_constant_s)
        scale = float(np.max(np.abs(qd) / self.v_max))
        return qd / scale if scale > 1.0 else qd  # keep the direction: scale, do not clip


class DLSController(Controller):
    name = "dls"

    def __init__(self, psm: PSM, config: ServoConfig) -> None:
        super().__init__(psm, config)
        self.law = DLSLaw(psm, config.dls, self.safety.v_max)

    def _propose(self, q: NDArray[np.float64], qd: NDArray[np.float64], target: ServoTarget) -> Proposal:
        return Proposal(self.law.velocity(q, target), CommandSource.DLS)
