"""eq. (1) against a hand-computed case and frame consistency."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InvalidInput
from planner.frames import rot_x, rot_z, transform
from servo.pbvs import FOLLOW_OFFSET_WS, pbvs_error


def test_error_in_both_frames() -> None:
    T_ws_ee = transform(rot_x(np.pi), np.array([0.0, 0.0, 0.12]))  # camera 12 cm above ws, looking down
    T_rc_ws = transform(rot_z(np.pi / 2), np.array([0.01, -0.02, -0.15]))
    p_ee = np.array([0.005, -0.003, 0.11])  # target 11 cm in front of the camera
    T_rc_tip = transform(np.eye(3), np.array([0.0, 0.0, -0.12]))
    e = pbvs_error(p_ee, T_ws_ee, T_rc_ws, T_rc_tip)
    # By hand: ws target = (0.005, 0.003, 0.01); tip in ws = R^T (p - t) = Rz(-90) (-0.01, 0.02, 0.03).
    np.testing.assert_allclose(e.s_target_ws, [0.005, 0.003, 0.01], atol=1e-15)
    np.testing.assert_allclose(e.s_tip_ws, [0.02, 0.01, 0.03], atol=1e-15)
    np.testing.assert_allclose(e.e_ws, [-0.015, -0.007, -0.02], atol=1e-15)
    # The /rc error moves the tip onto the target's /rc position.
    np.testing.assert_allclose(T_rc_tip[:3, 3] + e.e_rc, e.target_rc, atol=1e-15)
    assert e.norm == pytest.approx(np.linalg.norm([-0.015, -0.007, -0.02]))


def test_follow_offset_is_along_ws_z() -> None:
    T = transform(np.eye(3), np.zeros(3))
    e0 = pbvs_error([0.0, 0.0, 0.1], T, T, T)
    e1 = pbvs_error([0.0, 0.0, 0.1], T, T, T, offset_ws=FOLLOW_OFFSET_WS)
    np.testing.assert_allclose(e1.s_target_ws - e0.s_target_ws, [0.0, 0.0, 0.025], atol=1e-15)


def test_bad_inputs() -> None:
    T = np.eye(4)
    with pytest.raises(InvalidInput, match="p_target_ee"):
        pbvs_error([np.nan, 0, 0], T, T, T)
    with pytest.raises(InvalidInput, match="T_rc_ws"):
        pbvs_error([0, 0, 0.1], T, np.eye(3), T)
