"""The reality gap moves the TRUE tip away from the nominal FK of the measured joints by the configured
amount; at zero gap both agree."""

from __future__ import annotations

import numpy as np
import pytest

from planner.kinematics import PSM
from sim_bridge.world import SimWorld


def test_zero_gap_true_tip_equals_nominal(world):
    world.reset()
    world.arm.move_jp([0.2, -0.1, 0.15, 0.3, 0.2, -0.2])
    while world.arm.is_busy():
        world.tick()
    gt = world.ground_truth
    np.testing.assert_allclose(gt.T_rc_tip(), world.arm.measured_cp().T_rc_tip, atol=1e-9)


def test_gap_moves_the_true_tip_by_the_configured_amount():
    psm = PSM.default()
    with SimWorld("sim_gap.yaml") as w:
        gap = w.cfg.reality_gap
        q_cmd = np.array([0.1, -0.15, 0.15, 0.3, 0.2, -0.2])
        w.arm.move_jp(q_cmd)
        while w.arm.is_busy():
            w.tick()
        w.run_for(0.2)
        q_meas = w.arm.measured_js().position
        np.testing.assert_allclose(q_meas, q_cmd, atol=2e-4)  # the robot believes it got there
        q_true = w.ground_truth.q_true()
        expected_true = q_meas + np.array(gap.joint_offsets)
        expected_true[2] = gap.insertion_scale * q_meas[2] + gap.joint_offsets[2]
        np.testing.assert_allclose(q_true, expected_true, atol=1e-12)
        T_true = w.ground_truth.T_rc_tip()
        np.testing.assert_allclose(T_true, psm.fk(q_true), atol=1e-9)
        err = np.linalg.norm(T_true[:3, 3] - w.arm.measured_cp().T_rc_tip[:3, 3])
        assert err == pytest.approx(np.linalg.norm(psm.fk(expected_true)[:3, 3] - psm.fk(q_meas)[:3, 3]), abs=1e-9)
        assert 0.5e-3 < err < 2e-3  # "about 1 mm at the tip, like a calibrated dVRK"
