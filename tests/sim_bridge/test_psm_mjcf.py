"""The MuJoCo PSM is generated from the kinematic config and its tool tip equals `PSM.fk`."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from planner.errors import ConfigError
from planner.frames import inverse, transform
from planner.kinematics import PSM
from planner.psm_params import JointType, load_psm_params
from sim_bridge.config import load_sim_config
from sim_bridge.psm_mjcf import EEF_BODY, JAW_JOINTS, TIP_SITE, arm_element, standalone_xml

FK_TOL = 1e-6  # [m] and [-] (rotation-matrix entries): the agreement bound


@pytest.fixture(scope="module")
def standalone():
    cfg = load_sim_config()
    params = load_psm_params(cfg.arm.kinematics)
    model = mujoco.MjModel.from_xml_string(standalone_xml(params, cfg.arm, cfg.contact))
    return params, model, mujoco.MjData(model)


def test_tip_site_equals_planner_fk_at_random_configurations(standalone):
    params, m, d = standalone
    psm = PSM.default()
    rng = np.random.default_rng(42)
    site = m.site(TIP_SITE).id
    qadr = [m.jnt_qposadr[m.joint(j.name).id] for j in params.joints]
    worst_p = worst_r = 0.0
    for _ in range(300):
        q = rng.uniform(psm.lower, psm.upper)
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        T = psm.fk(q)
        worst_p = max(worst_p, float(np.abs(d.site_xpos[site] - T[:3, 3]).max()))
        worst_r = max(worst_r, float(np.abs(d.site_xmat[site].reshape(3, 3) - T[:3, :3]).max()))
    assert worst_p < FK_TOL
    assert worst_r < FK_TOL


def test_check_values_of_psm_md(standalone):
    """docs/psm.md: at q = (0, 0, 0.12, 0, 0, 0) the tip is at (0, 0, -0.1135), R = [[0,1,0],[1,0,0],[0,0,-1]]."""
    _params, m, d = standalone
    d.qpos[:] = 0.0
    d.qpos[m.jnt_qposadr[m.joint("insertion").id]] = 0.12
    mujoco.mj_kinematics(m, d)
    s = m.site(TIP_SITE).id
    np.testing.assert_allclose(d.site_xpos[s], [0.0, 0.0, -0.1135], atol=1e-12)
    np.testing.assert_allclose(d.site_xmat[s].reshape(3, 3), [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-12)


def test_joints_follow_the_config(standalone):
    params, m, _ = standalone
    for spec in params.joints:
        j = m.joint(spec.name)
        expected = mujoco.mjtJoint.mjJNT_SLIDE if spec.type is JointType.PRISMATIC else mujoco.mjtJoint.mjJNT_HINGE
        assert j.type[0] == expected
        np.testing.assert_allclose(j.range, [spec.lower, spec.upper])
        np.testing.assert_allclose(j.axis, [0.0, 0.0, 1.0])
    order = [m.joint(i).name for i in range(m.njnt)]
    assert order[:6] == [j.name for j in params.joints]  # chain order: yaw, pitch, insertion, roll, wrist
    for name in JAW_JOINTS:  # each blade turns half the jaw angle
        np.testing.assert_allclose(m.joint(name).range, [0.5 * params.jaw.lower, 0.5 * params.jaw.upper])
    assert m.body(EEF_BODY).id > 0


def test_jaw_blades_are_as_long_as_the_config_says(standalone):
    params, m, _ = standalone
    for g in ("jaw_blade_a_pad", "jaw_blade_b_pad"):
        assert 2 * m.geom(g).size[2] == pytest.approx(params.jaw.length)


def test_changed_kinematics_change_the_model():
    """Generated, not copied: a different DH value moves the MuJoCo tip by the same amount as PSM.fk."""
    cfg = load_sim_config()
    params = load_psm_params(cfg.arm.kinematics)
    joints = list(params.joints)
    joints[5] = dataclasses.replace(joints[5], a=joints[5].a + 0.003)
    changed = dataclasses.replace(params, joints=tuple(joints))
    m = mujoco.MjModel.from_xml_string(standalone_xml(changed, cfg.arm, cfg.contact))
    d = mujoco.MjData(m)
    q = np.array([0.1, -0.2, 0.15, 0.3, 0.4, -0.5])
    d.qpos[:6] = q
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.site_xpos[m.site(TIP_SITE).id], PSM(changed).fk(q)[:3, 3], atol=1e-12)


def test_dynamics_config_must_name_the_kinematic_joints():
    cfg = load_sim_config()
    params = load_psm_params(cfg.arm.kinematics)
    bad = dataclasses.replace(cfg.arm, link_names=("a", "b", "c", "d", "e", "f"))
    with pytest.raises(ConfigError) as exc:
        arm_element(params, bad)
    assert exc.value.key_path == "arm.links"


def test_tip_in_the_robosuite_env_equals_planner_fk(world):
    """The same agreement inside the assembled robosuite model, with the base at the configured RCM."""
    env = world.env
    m, d = env.sim.model._model, env.sim.data._data
    psm = PSM.default()
    np.testing.assert_allclose(world.ground_truth.T_world_rc(), world.cfg.arm.T_world_rc, atol=1e-12)
    saved = d.qpos.copy()
    rng = np.random.default_rng(7)
    try:
        for _ in range(50):
            q = rng.uniform(psm.lower, psm.upper)
            d.qpos[env.ids.arm_qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            T_rc_tip = inverse(world.ground_truth.T_world_rc()) @ world.ground_truth.T_world_tip()
            np.testing.assert_allclose(T_rc_tip, psm.fk(q), atol=FK_TOL)
    finally:
        d.qpos[:] = saved
        mujoco.mj_forward(m, d)
    assert transform(np.eye(3), np.zeros(3)).shape == (4, 4)


def test_joint_ranges_in_the_robosuite_env_are_radians_and_metres(world):
    m = world.env.sim.model._model
    prefix = world.env.robots[0].robot_model.naming_prefix
    for spec in world.params.joints:
        np.testing.assert_allclose(m.joint(prefix + spec.name).range, [spec.lower, spec.upper])
