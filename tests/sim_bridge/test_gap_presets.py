"""The dVRK and SRC reality-gap presets (docs/reality-gap.md, "Presets"): sizes over the Table I patch, a
rigid registration that cannot absorb them, backlash that reverses with the motion, a servo that stops short
by a bounded, seeded amount, `measured_js` apart from both the command and the truth, and SRC offsets drawn
within bounds per seed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation.registration import register_points
from planner.kinematics import PSM
from sim_bridge.config import load_sim_config
from sim_bridge.gap_model import GapDynamics, grip_load, play
from sim_bridge.gap_study import gap_grid, workspace_grid
from sim_bridge.reality_gap import JointGap
from sim_bridge.world import SimWorld

Q = np.array([0.1, -0.12, 0.15, 0.3, 0.2, -0.2])


def _dynamics(name: str, **override: object) -> tuple[GapDynamics, PSM]:
    cfg = load_sim_config(name)
    gap = dataclasses.replace(cfg.reality_gap, **override) if override else cfg.reality_gap
    psm = PSM.from_config(cfg.arm.kinematics)
    return GapDynamics(gap, JointGap.from_config(gap, psm.params), psm, np.array([0.0, 0.0, -9.81])), psm


@pytest.fixture(scope="module")
def dvrk_grid():
    cfg = load_sim_config("sim_gap_dvrk.yaml")
    psm = PSM.from_config(cfg.arm.kinematics)
    return gap_grid(cfg, psm, workspace_grid(200, 0), seed=1, episode_seed=0)


def test_dvrk_raw_nominal_fk_error_is_about_3_mm(dvrk_grid):
    # Hwang et al. 2020: 2.96 mm mean tracking error of a factory-calibrated dVRK (FK of the command).
    raw = np.linalg.norm(dvrk_grid.tip_true - dvrk_grid.tip_command, axis=1)
    assert 2.5e-3 <= raw.mean() <= 3.5e-3
    raw_meas = np.linalg.norm(dvrk_grid.tip_true - dvrk_grid.tip_measured, axis=1)
    assert 2.5e-3 <= raw_meas.mean() <= 3.5e-3


def test_a_rigid_registration_cannot_absorb_the_dvrk_gap(dvrk_grid):
    # The measure (docs/reality-gap.md): p95 over the workspace after the BEST rigid fit of the true tips
    # onto nominal FK of the command; onto FK of the measured joints (the touch registration's data) the max.
    fit = register_points(dvrk_grid.tip_command, dvrk_grid.tip_true)
    assert np.percentile(fit.residuals, 95) >= 1e-3
    fit_meas = register_points(dvrk_grid.tip_measured, dvrk_grid.tip_true)
    assert fit_meas.residuals.max() >= 1e-3
    # while the rigid sim_gap.yaml is absorbed almost entirely
    cfg = load_sim_config("sim_gap.yaml")
    psm = PSM.from_config(cfg.arm.kinematics)
    g = gap_grid(cfg, psm, workspace_grid(100, 0), seed=1)
    assert register_points(g.tip_command, g.tip_true).residuals.max() < 0.5e-3


def test_play_operator_known_answer():
    h = np.array([0.5])
    y = np.array([0.0])
    for x, want in ((1.0, 0.5), (2.0, 1.5), (1.8, 1.5), (0.5, 1.0), (0.9, 1.0)):
        y = play(y, np.array([x]), h)
        assert y[0] == pytest.approx(want)


def test_backlash_reverses_with_the_motion_direction():
    dyn, _ = _dynamics("sim_gap_dvrk.yaml", servo_stop_short=(0.0,) * 6, shaft_sag_m=0.0)
    b = np.array(dyn.config.backlash)
    dyn.reset(Q, 0)
    dyn.approach(Q, np.ones(6))
    up = dyn.state(0.0, Q, Q, 0.0).backlash  # motor - link
    np.testing.assert_allclose(up, b / 2, atol=1e-12)  # the link lags behind, half the band
    dyn.approach(Q, -np.ones(6))
    np.testing.assert_allclose(dyn.state(0.0, Q, Q, 0.0).backlash, -b / 2, atol=1e-12)
    np.testing.assert_allclose(dyn.measured(dyn.true_joints(0.0), 0.0), Q, atol=1e-7)  # motor on the command
    # the true joints at the same command differ by the full band (insertion scaled)
    q_up = (dyn.approach(Q, np.ones(6)), dyn.true_joints(0.0))[1]
    q_down = (dyn.approach(Q, -np.ones(6)), dyn.true_joints(0.0))[1]
    np.testing.assert_allclose((q_down - q_up)[[0, 1, 3, 4, 5]], b[[0, 1, 3, 4, 5]], atol=1e-12)


def test_servo_stops_short_by_a_bounded_seeded_amount():
    def stops(seed: int) -> np.ndarray:
        dyn, _ = _dynamics("sim_gap_dvrk.yaml")
        dyn.reset(Q, seed)
        out = []
        for k in range(6):
            dyn.approach(Q, np.ones(6) * (-1) ** k)
            out.append(dyn.state(0.0, Q, Q, 0.0).stop_short)
        return np.array(out)

    a, b = stops(3), stops(3)
    np.testing.assert_array_equal(a, b)  # reproducible from the seed
    assert not np.array_equal(a, stops(4))
    w = np.array(load_sim_config("sim_gap_dvrk.yaml").reality_gap.servo_stop_short)
    assert np.all(np.abs(a) <= w + 1e-15)
    assert np.all(np.abs(a).max(axis=0) > 0)
    signs = np.sign(a[:, 0])  # short of the set-point: on the side it came from
    np.testing.assert_array_equal(signs, [1, -1, 1, -1, 1, -1])


def test_measured_js_differs_from_command_and_truth_in_the_simulator():
    with SimWorld("sim_gap_dvrk.yaml") as w:
        w.reset(episode_seed=5)
        psm = PSM(w.params)
        w.arm.move_jp(Q)
        while w.arm.is_busy():
            w.tick()
        w.run_for(0.3)
        q_meas = w.arm.measured_js().position
        state = w.arm.gap_state()
        np.testing.assert_allclose(state.q_command, Q)
        np.testing.assert_allclose(q_meas, state.q_motor, atol=2e-4)  # the motor side, settled
        tip_cmd, tip_meas = psm.fk(Q)[:3, 3], psm.fk(q_meas)[:3, 3]
        tip_true = w.ground_truth.T_rc_tip()[:3, 3]
        assert np.linalg.norm(tip_meas - tip_cmd) > 0.3e-3
        assert np.linalg.norm(tip_meas - tip_true) > 0.3e-3
        assert np.linalg.norm(tip_true - tip_cmd) > 0.3e-3
        assert w.arm.gap_state().grip_load == 0.0  # jaws open, nothing squeezed


def test_the_grip_deflects_the_true_wrist():
    dyn, _ = _dynamics("sim_gap_dvrk.yaml")
    dyn.reset(Q, 0)
    d = dyn.true_joints(1.0) - dyn.true_joints(0.0)
    np.testing.assert_allclose(d, dyn.config.grip_deflection, atol=1e-15)
    assert grip_load(-0.5, 0.1) == 1.0
    assert grip_load(-0.05, 0.1) == 0.5
    assert grip_load(0.05, 0.1) == 0.0


def test_src_offsets_drawn_within_bounds_and_reproducible():
    dyn, _ = _dynamics("sim_gap_src.yaml")
    base = np.array(dyn.config.joint_offsets)
    bound = np.r_[dyn.config.random_offsets, np.zeros(3)]
    np.testing.assert_allclose(bound[:3], [np.deg2rad(5.0), np.deg2rad(5.0), 0.005], rtol=1e-3)
    draws = []
    for seed in range(20):
        dyn.reset(Q, seed)
        draws.append(dyn.offsets - base)
    draws = np.array(draws)
    assert np.all(np.abs(draws) <= bound + 1e-15)
    assert np.all(draws[:, 3:] == 0.0)
    assert np.all(np.ptp(draws[:, :3], axis=0) > 0.5 * bound[:3])
    dyn.reset(Q, 7)
    again = dyn.offsets.copy()
    dyn.reset(Q, 7)
    np.testing.assert_array_equal(again, dyn.offsets)


def test_today_gap_configs_have_no_dynamics():
    for name in ("sim_default.yaml", "sim_gap.yaml", "sim_gap_fast.yaml"):
        assert load_sim_config(name).reality_gap.is_rigid
    for name in ("sim_gap_dvrk.yaml", "sim_gap_dvrk_fast.yaml", "sim_gap_src.yaml", "sim_gap_src_fast.yaml"):
        assert not load_sim_config(name).reality_gap.is_rigid
    fast = load_sim_config("sim_gap_dvrk_fast.yaml")
    assert fast.reality_gap == load_sim_config("sim_gap_dvrk.yaml").reality_gap
    assert fast.camera.msaa_samples == 0
