"""The bench is a registered robosuite env with a registered robot and gripper, and steps through robosuite."""

from __future__ import annotations

import numpy as np

from sim_bridge.env import ENV_NAME, PsmNeedleEnv
from sim_bridge.robosuite_models import GRIPPER_NAME, ROBOT_NAME


def test_registered(world):
    from robosuite.environments.base import REGISTERED_ENVS
    from robosuite.models.grippers import GRIPPER_MAPPING
    from robosuite.models.robots.robot_model import REGISTERED_ROBOTS
    from robosuite.robots import ROBOT_CLASS_MAPPING

    assert REGISTERED_ENVS[ENV_NAME] is PsmNeedleEnv
    assert ROBOT_NAME in REGISTERED_ROBOTS
    assert ROBOT_NAME in ROBOT_CLASS_MAPPING
    assert GRIPPER_NAME in GRIPPER_MAPPING
    assert isinstance(world.env, PsmNeedleEnv)
    assert world.env.robots[0].robot_model.arm_joints[:6] == [
        world.env.robots[0].robot_model.naming_prefix + j.name for j in world.params.joints]


def test_env_step_advances_physics_by_one_control_period(world):
    world.reset()
    env = world.env
    d = env.sim.data._data
    t0 = d.time
    target = np.r_[world.params.q_home + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.5]
    for _ in range(250):
        env.step(target)
    assert d.time - t0 == np.float64(250 * world.period) or abs(d.time - t0 - 0.5) < 1e-9
    np.testing.assert_allclose(d.qpos[env.ids.arm_qpos_adr], target[:-1], atol=1e-4)
    assert abs(d.qpos[env.ids.jaw_qpos_adr].sum() - 0.5) < 2e-3
    world.reset()
