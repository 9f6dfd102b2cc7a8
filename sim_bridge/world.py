"""`SimWorld`: builds the robosuite bench from a `SimConfig` and owns the control-tick loop.

One `tick` (= one control period, `SimClock.tick`):
1. running `move_jp` trajectories write their servo targets for the end of the tick;
2. the assistant's grasper moves along its path (mocap pose);
3. ``env.step(targets)``: robosuite runs the physics substeps;
4. the camera renders if a frame is due (25 Hz by default; never per physics step).

What the control loop may use: `arm` (ArmInterface), `camera` (CameraInterface), `clock`
(ClockInterface). `grasper` is the assistant (the scenario, not the robot). `ground_truth` is for
scoring only.

SimWorld is the composition root: it builds `PsmNeedleEnv` with ``crtk_mode=True`` (no robosuite
observables, reward or success inside `env.step`) and hands each part only the handles it uses
(`sim_bridge.handles`: the MuJoCo model and data, the resolved ids, the sim time, the kinematics refresh)
plus its config values, the PSM params and the reality gap. No part imports this module.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

from planner.command_rules import CommandRules
from planner.psm_params import PSMParams, load_psm_params
from sim_bridge._robosuite import import_robosuite
from sim_bridge.calibration_scene import CalibrationSession
from sim_bridge.config import DEFAULT_SIM_CONFIG, SimConfig, load_sim_config
from sim_bridge.contacts import ContactLog
from sim_bridge.errors import SimStateError
from sim_bridge.grasper import AssistantGrasper
from sim_bridge.ground_truth import GroundTruth
from sim_bridge.handles import KinematicsSync, TickCounter
from sim_bridge.interfaces import StereoFrame
from sim_bridge.psm_mjcf import check_arm_config, tool_band_geom
from sim_bridge.reality_gap import JointGap
from sim_bridge.scene import LEFT_CAMERA
from sim_bridge.sim_arm import SimArm
from sim_bridge.sim_camera import SimCamera


class SimClock:
    """The control loop's `ClockInterface`: sim time; `tick` advances the world by one control period."""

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
    """The simulated bench, and the one place that wires its parts: each part gets the narrow handles it
    uses (`sim_bridge.handles`), never the world. Use as a context manager, or call `close`."""

    def __init__(self, cfg: SimConfig | str | Path | None = None, command_rules: CommandRules | None = None) -> None:
        """`command_rules`: what `arm` refuses beyond its joint rules (the servo's cone, box and velocity;
        `experiments.trial.sim.arm_command_rules`); None checks the joint rules only."""
        if cfg is None or isinstance(cfg, str | Path):
            cfg = load_sim_config(cfg if cfg is not None else DEFAULT_SIM_CONFIG)
        self.cfg: SimConfig = cfg
        self.params: PSMParams = load_psm_params(cfg.arm.kinematics)
        check_arm_config(self.params, cfg.arm)
        self.gap = JointGap.from_config(cfg.reality_gap, self.params)
        self._ticks = TickCounter(1.0 / cfg.physics.control_rate)
        self.period = self._ticks.period
        self.env = self._make_env()
        self.env.reset()
        env = self.env
        mj, ids = env.mj, env.ids
        if mj is None or ids is None or env.assistant is None:
            raise SimStateError("the robosuite env was not built (no model handles after reset)")
        self._mj, self._ids = mj, ids
        self._kinematics = KinematicsSync(mj, self._ticks)
        self.grasper: AssistantGrasper = env.assistant
        self.arm = SimArm(mj, ids, env.action_targets, self.params, self.gap, self._ticks,
                          cfg.arm.velocity_feedforward, command_rules)
        self.clock = SimClock(self)
        # Every unplanned contact, per tick (ground truth for the record: `GroundTruth.unplanned_contacts`).
        self.contacts = ContactLog(mj, ids, lambda: self.grasper.is_holding,
                                   lambda: float(self.arm.jaw.setpoint_js().position[0]))
        self.ground_truth = GroundTruth(mj, ids, self._kinematics, cfg, self.grasper, self._ticks, self.contacts,
                                        tool_features=self.params.tool_features)
        self._camera: SimCamera | None = None
        self.episode_seed: int | None = None  # see `reset`
        self._closed = False

    def _make_env(self):  # noqa: ANN202  (robosuite type)
        robosuite = import_robosuite()

        from sim_bridge.env import ENV_NAME
        from sim_bridge.robosuite_models import GRIPPER_NAME, ROBOT_NAME, controller_config

        cfg = self.cfg
        # crtk_mode: the arm, camera and clock below drive the env; no observables, reward or success.
        return robosuite.make(
            ENV_NAME, robots=ROBOT_NAME, gripper_types=GRIPPER_NAME, sim_config=cfg, psm_params=self.params,
            crtk_mode=True, use_object_obs=False, controller_configs=controller_config(), has_renderer=False,
            has_offscreen_renderer=False, use_camera_obs=False, render_camera=LEFT_CAMERA, camera_names=LEFT_CAMERA,
            control_freq=cfg.physics.control_rate, horizon=2**62, ignore_done=True, hard_reset=False,
            initialization_noise=None, lite_physics=True,
        )

    # ------------------------------------------------------------------------- time

    @property
    def tick_index(self) -> int:
        """Control ticks since the last reset."""
        return self._ticks.tick_index

    @property
    def time(self) -> float:
        """Sim time [s] (control ticks x period, exact)."""
        return self._ticks.now()

    def tick(self) -> None:
        if self._closed:
            raise SimStateError("the world is closed")
        t_next = (self._ticks.tick_index + 1) * self.period
        self.arm._before_step(t_next)
        self.grasper.update(t_next)
        self.env.step(self.env.action_targets)
        self._ticks.advance()
        self.contacts.update(self._ticks.now())
        if self._camera is not None:
            self._camera._after_step(self._ticks.now())

    def sync_kinematics(self) -> None:
        """Make body/site poses match the current qpos (after `mj_step` they lag by one physics step)."""
        self._kinematics.sync()

    def run_for(self, duration: float) -> None:
        """Advance `duration` [s] of sim time (whole ticks), with the current commands."""
        for _ in range(round(duration / self.period)):
            self.tick()

    # ------------------------------------------------------------------------- parts

    @property
    def camera(self) -> SimCamera:
        """The stereo endoscope; created (and streaming at its rate) on first use."""
        if self._camera is None:
            bands = []
            if self.cfg.arm.tool_bands:
                prefix = self.env.robots[0].robot_model.naming_prefix
                bands = [prefix + tool_band_geom(f.name) for f in self.params.tool_features]
            self._camera = SimCamera(self._mj, self.cfg.camera, self._kinematics, self._ticks, self.episode_seed,
                                     tuple(bands))
        return self._camera

    def calibration_session(self) -> CalibrationSession:
        """Calibration mode: parks the needle and the grasper; the session's `close` resets the world."""

        def capture_now(apply_faults: bool) -> StereoFrame:
            return self.camera.capture_now(apply_faults=apply_faults)  # the camera starts on first capture

        return CalibrationSession(mj=self._mj, ids=self._ids, cfg=self.cfg, ground_truth=self.ground_truth,
                                  capture_now=capture_now, grasper=self.grasper, clock=self._ticks,
                                  reset_bench=self.reset)

    def reset(self, episode_seed: int | None = None) -> None:
        """Back to the initial state: arm at home, needle in the assistant's hand, time 0.

        `episode_seed`, if given, reseeds the camera's fault generator from ``(faults.seed, episode_seed)``,
        so an episode's noise, drops and latency do not depend on the episodes run before it in this world
        (parallel and resumed runs then reproduce serial ones).
        """
        self.env.reset()
        self.episode_seed = episode_seed
        self._ticks.reset()
        self._kinematics.mark_synced()
        self.grasper.reset()
        self.contacts.reset()
        self.arm._reset(episode_seed)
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
