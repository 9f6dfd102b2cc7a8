"""`SimWorld`: builds the robosuite bench from a `SimConfig` and owns the control-tick loop.

One `tick` (= one control period, `SimClock.tick`):
1. running `move_jp` trajectories write their servo targets for the end of the tick;
2. the assistant's grasper moves along its path (mocap pose);
3. ``env.step(targets)``: robosuite runs the physics substeps;
4. the camera renders if a frame is due (25 Hz by default; never per physics step).

What the control loop may use: `arm` (ArmInterface), `camera` (CameraInterface), `clock`
(ClockInterface). `grasper` is the assistant (the scenario, not the robot). `ground_truth` is for
scoring only.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import mujoco
import numpy as np

from planner.psm_params import PSMParams, load_psm_params
from sim_bridge._robosuite import import_robosuite
from sim_bridge.config import DEFAULT_SIM_CONFIG, SimConfig, load_sim_config
from sim_bridge.errors import SimStateError
from sim_bridge.grasper import AssistantGrasper
from sim_bridge.ground_truth import GroundTruth
from sim_bridge.psm_mjcf import check_arm_config
from sim_bridge.reality_gap import JointGap
from sim_bridge.scene import LEFT_CAMERA
from sim_bridge.sim_arm import SimArm
from sim_bridge.sim_camera import SimCamera


class SimClock:
    """Sim time: `tick` advances the world by one control period."""

    def __init__(self, world: SimWorld) -> None:
        self._w = world

    @property
    def period(self) -> float:
        return self._w.period

    def now(self) -> float:
        return self._w.time

    def tick(self) -> None:
        self._w.tick()


class SimWorld:
    """The simulated bench. Use as a context manager, or call `close`."""

    def __init__(self, cfg: SimConfig | str | Path | None = None) -> None:
        if cfg is None or isinstance(cfg, str | Path):
            cfg = load_sim_config(cfg if cfg is not None else DEFAULT_SIM_CONFIG)
        self.cfg: SimConfig = cfg
        self.params: PSMParams = load_psm_params(cfg.arm.kinematics)
        check_arm_config(self.params, cfg.arm)
        self.gap = JointGap.from_config(cfg.reality_gap, self.params)
        self.period = 1.0 / cfg.physics.control_rate
        self.tick_index = 0
        self.env = self._make_env()
        self.env.reset()
        assert self.env.layout is not None
        m, d = self.env.sim.model._model, self.env.sim.data._data
        self.grasper = AssistantGrasper(m, d, cfg.grasper, self.env.layout.T_needle_grasper,
                                        self.env.layout.T_world_grasper0)
        self.arm = SimArm(self)
        self.clock = SimClock(self)
        self.ground_truth = GroundTruth(self)
        self._camera: SimCamera | None = None
        self.episode_seed: int | None = None  # see `reset`
        self._closed = False
        self._kinematics_tick = 0

    def _make_env(self):  # noqa: ANN202  (robosuite type)
        robosuite = import_robosuite()
        import robosuite.macros as macros

        from sim_bridge.env import ENV_NAME
        from sim_bridge.robosuite_models import GRIPPER_NAME, ROBOT_NAME, ModelBuild, building, controller_config

        cfg = self.cfg
        build = ModelBuild(self.params, cfg.arm, cfg.contact, self.gap.to_true(np.array(self.params.q_home)),
                           cfg.arm.jaw.initial_angle)
        saved = macros.SIMULATION_TIMESTEP
        macros.SIMULATION_TIMESTEP = cfg.physics.timestep
        try:
            with building(build):
                return robosuite.make(
                    ENV_NAME, robots=ROBOT_NAME, gripper_types=GRIPPER_NAME, sim_config=cfg,
                    arm_joint_names=tuple(j.name for j in self.params.joints),
                    controller_configs=controller_config(), has_renderer=False, has_offscreen_renderer=False,
                    use_camera_obs=False, render_camera=LEFT_CAMERA, camera_names=LEFT_CAMERA,
                    control_freq=cfg.physics.control_rate, horizon=2**62, ignore_done=True, hard_reset=False,
                    initialization_noise=None, lite_physics=True,
                )
        finally:
            macros.SIMULATION_TIMESTEP = saved

    # ------------------------------------------------------------------------- time

    @property
    def time(self) -> float:
        """Sim time [s] (control ticks x period, exact)."""
        return self.tick_index * self.period

    def tick(self) -> None:
        if self._closed:
            raise SimStateError("the world is closed")
        t_next = (self.tick_index + 1) * self.period
        self.arm._before_step(t_next)
        self.grasper.update(t_next)
        self.env.step(self.env.action_targets)
        self.tick_index += 1
        if self._camera is not None:
            self._camera._after_step(self.time)

    def sync_kinematics(self) -> None:
        """Make body/site poses match the current qpos (after `mj_step` they lag by one physics step)."""
        if self._kinematics_tick != self.tick_index:
            mujoco.mj_kinematics(self.env.sim.model._model, self.env.sim.data._data)
            self._kinematics_tick = self.tick_index

    def run_for(self, duration: float) -> None:
        """Advance `duration` [s] of sim time (whole ticks), with the current commands."""
        for _ in range(round(duration / self.period)):
            self.tick()

    # ------------------------------------------------------------------------- parts

    @property
    def camera(self) -> SimCamera:
        """The stereo endoscope; created (and streaming at its rate) on first use."""
        if self._camera is None:
            self._camera = SimCamera(self)
        return self._camera

    def reset(self, episode_seed: int | None = None) -> None:
        """Back to the initial state: arm at home, needle in the assistant's hand, time 0.

        `episode_seed`, if given, reseeds the camera's fault generator from ``(faults.seed, episode_seed)``,
        so an episode's noise, drops and latency do not depend on the episodes run before it in this world
        (parallel and resumed runs then reproduce serial ones).
        """
        self.env.reset()
        self.episode_seed = episode_seed
        self.tick_index = 0
        self._kinematics_tick = 0
        self.grasper.reset()
        self.arm._reset()
        if self._camera is not None:
            self._camera._reset(episode_seed)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._camera is not None:
            self._camera.close()
        self.env.close()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
