"""`PsmNeedleEnv` as a standard robosuite env: `robosuite.make` with defaults, robosuite's observables,
GymWrapper, and a task whose success is "needle held through a lift" on the same physics as SimWorld."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import robosuite
from gymnasium import spaces
from robosuite.wrappers import GymWrapper

from sim_bridge.env import ENV_NAME, PsmNeedleEnv
from sim_bridge.errors import InvalidEnvArgument
from sim_bridge.needle_task import (
    GRASP_REWARD,
    REACH_GAIN,
    SUCCESS_REWARD,
    ReleaseRule,
    TaskSpec,
    TaskState,
    is_success,
    task_reward,
)
from sim_bridge.robosuite_models import ROBOT_NAME
from sim_bridge.scene import LEFT_CAMERA, RIGHT_CAMERA
from tests.sim_bridge.helpers import scripted_grasp

SIZE = 96  # [px] low-resolution cameras keep the episode test fast
STEPS = 20


@pytest.fixture(scope="module")
def env():
    e = robosuite.make(ENV_NAME, robots=ROBOT_NAME, camera_widths=SIZE, camera_heights=SIZE)
    yield e
    e.close()


def test_make_with_defaults_uses_the_default_sim_config(env, world):
    assert isinstance(env, PsmNeedleEnv)
    assert env.sim.model.opt.timestep == world.cfg.physics.timestep
    assert env.control_timestep == pytest.approx(world.period, abs=0.0)
    assert env.camera_names == [LEFT_CAMERA, RIGHT_CAMERA]
    np.testing.assert_allclose(env.sim.model._model.body_pos[env.ids.needle_body],
                               world.cfg.needle.T_world_needle[:3, 3], atol=1e-12)


def test_observations_hold_both_endoscope_images_and_the_proprioception(env):
    obs = env.reset()
    for cam in (LEFT_CAMERA, RIGHT_CAMERA):
        image = obs[f"{cam}_image"]
        assert image.shape == (SIZE, SIZE, 3)
        assert image.dtype == np.uint8
        assert image.std() > 5.0  # the boards and the needle, not a blank frame
    assert not np.array_equal(obs[f"{LEFT_CAMERA}_image"], obs[f"{RIGHT_CAMERA}_image"])  # a stereo pair
    q_home = np.array(env.psm_params.q_home)
    np.testing.assert_allclose(obs["robot0_joint_pos"], q_home, atol=1e-9)
    np.testing.assert_array_equal(obs["robot0_joint_vel"], np.zeros(6))
    assert obs["robot0_proprio-state"].shape[0] >= 6 + 6 + 3 + 4
    assert obs["assistant_holding"] == 1.0
    np.testing.assert_array_equal(obs["jaw_contacts"], [0.0, 0.0])


# robosuite's GymWrapper builds its observation Box from float64 infinities, which Gymnasium warns about.
@pytest.mark.filterwarnings("ignore:.*Box (low|high)'s precision lowered:UserWarning")
def test_gym_wrapper_runs_a_random_episode_with_finite_values(env):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spaces.Box(*env.action_spec)  # the action bounds are float32 already: no precision warning
    gym_env = GymWrapper(env)
    obs, _ = gym_env.reset(seed=0)
    low, high = env.action_spec
    np.testing.assert_allclose(gym_env.action_space.low, [j.lower for j in env.psm_params.joints]
                               + [env.psm_params.jaw.lower], atol=1e-6)
    assert (gym_env.action_space.low == low).all()
    assert (gym_env.action_space.high == high).all()
    assert (low.astype(np.float64) >= [j.lower for j in env.psm_params.joints] + [env.psm_params.jaw.lower]).all()
    assert (high.astype(np.float64) <= [j.upper for j in env.psm_params.joints] + [env.psm_params.jaw.upper]).all()
    gym_env.action_space.seed(0)
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = gym_env.step(gym_env.action_space.sample())
        assert obs.shape == gym_env.observation_space.shape
        assert np.isfinite(obs).all()
        assert math.isfinite(reward)
        assert not terminated
        assert not truncated
        assert info["success"] is False
    q = env.sim.data.qpos[env.ids.arm_qpos_adr]
    assert np.isfinite(q).all()
    assert (q >= low[:-1] - 1e-3).all()
    assert (q <= high[:-1] + 1e-3).all()


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(InvalidEnvArgument) as exc:
        robosuite.make(ENV_NAME, robots=ROBOT_NAME, control_freq=300.0)  # 3.33 ms: not whole 1 ms steps
    assert exc.value.name == "control_freq"
    with pytest.raises(InvalidEnvArgument) as exc:
        robosuite.make(ENV_NAME, robots=ROBOT_NAME, grasp_fraction_from_tip=1.5)
    assert exc.value.name == "grasp_fraction_from_tip"


def test_simworld_drives_the_env_without_observables(world):
    world.reset()
    assert world.env.crtk_mode
    assert len(world.env._observables) == 0
    obs, reward, done, info = world.env.step(world.env.action_targets)
    assert (obs, reward, done, info) == ({}, 0.0, False, {})
    world.reset()


def test_a_scripted_grasp_replayed_in_the_default_env_is_the_same_physics_and_succeeds(world, monkeypatch):
    """SimWorld's servo targets of a scripted grasp, replayed through `env.step` of a default-built env: the
    states agree bit for bit until the env's assistant lets go (its own release rule), then the grasp holds
    through the lift and the env reports success with the full reward."""
    world.reset()
    targets, states = [], []
    step = world.env.step

    def recording_step(action):
        targets.append(np.array(action, copy=True))
        out = step(action)
        states.append(world.env.sim.data.qpos.copy())
        return out

    monkeypatch.setattr(world.env, "step", recording_step)
    scripted_grasp(world, 0.4, lift=0.010, hold=0.2)
    monkeypatch.undo()
    assert world.env._check_success()  # the same predicate on SimWorld's env, read on demand
    world.reset()
    assert not world.env._check_success()  # the assistant holds the needle: not a success

    replay = robosuite.make(ENV_NAME, robots=ROBOT_NAME, use_camera_obs=False, use_object_obs=False)
    try:
        replay.reset()
        released_at = None
        for k, action in enumerate(targets):
            _, reward, _, info = replay.step(action)
            if released_at is None:
                np.testing.assert_array_equal(replay.sim.data.qpos, states[k])
                if not info["assistant_holding"]:
                    released_at = k
        assert released_at is not None
        assert released_at * replay.control_timestep < len(targets) * replay.control_timestep - 1.0  # before the lift
        assert info["success"]
        assert reward == pytest.approx(1.0)
        assert replay.task_state().needle_rise == pytest.approx(0.010, abs=1e-3)
    finally:
        replay.close()


def _state(d: float, contacts: tuple[int, int] = (0, 0), rise: float = 0.0, holding: bool = True) -> TaskState:
    return TaskState(np.zeros(3), np.array([d, 0.0, 0.0]), contacts, rise, holding)


def test_task_reward_is_robosuite_lift_shaped_and_scaled():
    sparse, shaped = TaskSpec(), TaskSpec(reward_shaping=True)
    assert task_reward(_state(0.01), sparse) == 0.0
    assert task_reward(_state(0.01), shaped) == pytest.approx((1.0 - math.tanh(REACH_GAIN * 0.01)) / SUCCESS_REWARD)
    grasped = _state(0.0, contacts=(2, 1))
    assert task_reward(grasped, shaped) == pytest.approx((1.0 + GRASP_REWARD) / SUCCESS_REWARD)
    lifted = _state(0.0, contacts=(2, 1), rise=0.006, holding=False)
    assert is_success(lifted, sparse)
    assert task_reward(lifted, sparse) == pytest.approx(1.0)
    assert task_reward(lifted, TaskSpec(reward_scale=None)) == SUCCESS_REWARD
    assert not is_success(_state(0.0, contacts=(2, 1), rise=0.006, holding=True), sparse)  # still the assistant's
    assert not is_success(_state(0.0, contacts=(2, 0), rise=0.006, holding=False), sparse)  # one blade only
    assert not is_success(_state(0.0, contacts=(2, 1), rise=0.004, holding=False), sparse)  # not lifted enough


def test_release_rule_counts_consecutive_steps_with_both_blades():
    rule = ReleaseRule(0.2, 0.002)  # 100 steps
    assert not any(rule.update((1, 1)) for _ in range(99))
    assert not rule.update((1, 0))  # a gap restarts the count
    assert not any(rule.update((1, 1)) for _ in range(99))
    assert rule.update((3, 2))
    rule.reset()
    assert not rule.update((1, 1))
