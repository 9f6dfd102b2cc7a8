"""The position-based visual-servoing error of the paper's eq. (1): e(t) = s(m(t), a) - s*(t).

``s(m, a)``: the target seen by the stereo pair (the middle marker, or the planned grasp point), a point
in the left camera frame /ee mapped into the workspace /ws by the calibration ``a = T_ws_ee``.
``s*``: the tool tip from the robot's kinematics, mapped from /rc into /ws by ``T_rc_ws`` (inverted).
The error exists in both frames; the controllers take the /rc form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.state import NeedleEstimate
from planner.checks import as_transform, as_vector
from planner.frames import inverse

# The paper follows the needle at 2.5 cm along the workspace z axis (Sec. III-D).
FOLLOW_OFFSET_WS = (0.0, 0.0, 0.025)


@dataclass(frozen=True)
class PBVSError:
    """eq. (1) in both frames [m]: ``e_ws = s_target_ws - s_tip_ws`` and ``e_rc = R_rc_ws e_ws``."""

    s_target_ws: NDArray[np.float64]
    s_tip_ws: NDArray[np.float64]
    e_ws: NDArray[np.float64]
    e_rc: NDArray[np.float64]
    target_rc: NDArray[np.float64]

    @property
    def norm(self) -> float:
        return float(np.linalg.norm(self.e_ws))


def pbvs_error(p_target_ee: ArrayLike, T_ws_ee: ArrayLike, T_rc_ws: ArrayLike, T_rc_tip: ArrayLike,
               offset_ws: ArrayLike = (0.0, 0.0, 0.0)) -> PBVSError:
    """eq. (1) for a target point seen in /ee, plus an optional standoff `offset_ws` in /ws [m].

    With ``offset_ws = FOLLOW_OFFSET_WS`` this is the paper's following error: the tip is driven to the
    point 25 mm above the needle target along ws z.
    """
    p_ee = as_vector(p_target_ee, 3, "p_target_ee")
    A = as_transform(T_ws_ee, "T_ws_ee")
    B = as_transform(T_rc_ws, "T_rc_ws")
    T = as_transform(T_rc_tip, "T_rc_tip")
    off = as_vector(offset_ws, 3, "offset_ws")
    s_target_ws = A[:3, :3] @ p_ee + A[:3, 3] + off
    T_ws_rc = inverse(B)
    s_tip_ws = T_ws_rc[:3, :3] @ T[:3, 3] + T_ws_rc[:3, 3]
    e_ws = s_target_ws - s_tip_ws
    target_rc = B[:3, :3] @ s_target_ws + B[:3, 3]
    return PBVSError(s_target_ws=s_target_ws, s_tip_ws=s_tip_ws, e_ws=e_ws, e_rc=B[:3, :3] @ e_ws,
                     target_rc=target_rc)


def point_velocity_ee(est: NeedleEstimate, point_needle: ArrayLike) -> NDArray[np.float64] | None:
    """The velocity [m/s] in /ee of the needle-frame point `point_needle` [m] by the estimate's filtered
    velocities (``v + w x (R p)``), or None if the estimate has no pose or no velocity."""
    if est.velocity is None or est.T_ee_needle is None:
        return None
    v = np.asarray(est.velocity, dtype=np.float64)
    if est.angular_velocity is None:
        return v.copy()
    return v + np.cross(est.angular_velocity, est.T_ee_needle[:3, :3] @ as_vector(point_needle, 3, "point_needle"))
