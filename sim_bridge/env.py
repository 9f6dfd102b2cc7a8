"""`PsmNeedleEnv`: the robosuite environment of the bench (a `ManipulationEnv` with the `DvrkPsm` robot).

A standard robosuite env for users who train or script their own policies on this physics::

    import robosuite
    import sim_bridge.env  # registers PsmNeedleEnv, DvrkPsm and PsmJaws
    env = robosuite.make("PsmNeedleEnv", robots="DvrkPsm")  # configs/sim_default.yaml

Action (7): servo targets in TRUE joint coordinates, the 6 arm joints [rad, m] and the jaw angle [rad],
clipped to `action_spec` (the joint ranges of the kinematic config). robosuite runs
``control_timestep / model_timestep`` physics substeps per step; the targets are written to the MuJoCo
position servos once per step (`_pre_action` does nothing on the other substeps). robosuite's composite
controller is built but never runs (docs/stack.md).

Observations: robosuite's robot proprioception (``robot0_joint_pos``, ``robot0_joint_vel``, ``robot0_eef_pos``,
... in ``robot0_proprio-state``); with `use_object_obs` the TRUE needle state in ``object-state``
(privileged: the CRTK loop never sees it); with `use_camera_obs` one ``<camera>_image`` per name in
`camera_names` (default both endoscope cameras), rendered like `sim_bridge.sim_camera.SimCamera` (no faults)
at the camera's rate (default 25 Hz, held between frames) and in robosuite's ``macros.IMAGE_CONVENTION``.
Reward, success and the assistant's release: `sim_bridge.needle_task`.

`SimWorld` (sim_bridge.world) builds the same env with ``crtk_mode=True`` and drives it through the CRTK
arm, camera and clock interfaces: then no observable, reward, success or release rule runs inside `step`
(the per-tick cost stays robosuite's physics loop), and the ground truth is separate
(`sim_bridge.ground_truth`).
"""

from __future__ import annotations

import contextlib
from collections import OrderedDict
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim_bridge._robosuite import import_robosuite

import_robosuite()  # before robosuite's submodules: no import-time warnings

import robosuite.macros as macros  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import Arena  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402
from robosuite.utils.mjcf_utils import IMAGE_CONVENTION_MAPPING  # noqa: E402
from robosuite.utils.observables import Observable  # noqa: E402

from planner.frames import quat_wxyz  # noqa: E402
from planner.psm_params import PSMParams, load_psm_params  # noqa: E402
from sim_bridge.config import SimConfig, load_sim_config  # noqa: E402
from sim_bridge.env_sensors import ENDOSCOPE_CAMERAS, CameraSensors, object_sensors  # noqa: E402
from sim_bridge.errors import InvalidCommand, InvalidEnvArgument, SimStateError  # noqa: E402
from sim_bridge.grasper import ASSISTANT_WELD, GRASPER_BODY, AssistantGrasper  # noqa: E402
from sim_bridge.handles import BenchIds, MjHandles  # noqa: E402
from sim_bridge.needle import NEEDLE_BODY, NEEDLE_JOINT, NeedleGeometry  # noqa: E402
from sim_bridge.needle_task import ReleaseRule, TaskSpec, TaskState, is_success, read_task_state, task_reward  # noqa: E402
from sim_bridge.psm_mjcf import (  # noqa: E402
    GRIP_SITE,
    JAW_GEOMS,
    JAW_JOINTS,
    JAW_RGBA,
    JAW_SERVO,
    TIP_SITE,
    hide_collision_proxies,
    link_body,
)
from sim_bridge.reality_gap import JointGap  # noqa: E402
from sim_bridge.robosuite_models import (  # noqa: E402
    GRIPPER_NAME,
    ROBOT_NAME,
    ModelBuild,
    building,
    controller_config,
    write_xml,
)
from sim_bridge.scene import CLIP_FAR, CLIP_NEAR, LEFT_CAMERA, SceneLayout, arena_element  # noqa: E402

ENV_NAME = "PsmNeedleEnv"
JAW_RGBA_VALUES = tuple(float(v) for v in JAW_RGBA.split())
EPISODE_S = 10.0  # [s] the default horizon in sim time (the paper's whole task took 8 s)


class PsmNeedleEnv(ManipulationEnv):
    """The PSM, the needle, the assistant's grasper, the /ws boards and the stereo endoscope.

    `sim_config` defaults to configs/sim_default.yaml; `psm_params` to the kinematic config it names.
    `control_freq` defaults to the config's control rate and `horizon` to `EPISODE_S` of sim time; camera
    sizes default to the config's. `hard_reset` defaults to False: `reset` restores the whole scene in
    place (robosuite's True rebuilds the model each time and works too). The task arguments
    (`grasp_fraction_from_tip`, `lift_height`, `release_after_s`, `reward_shaping`, `reward_scale`) are
    those of `sim_bridge.needle_task.TaskSpec`. Other arguments are robosuite's.
    """

    def __init__(self, robots: str | list[str] = ROBOT_NAME, sim_config: SimConfig | None = None,
                 psm_params: PSMParams | None = None, *, crtk_mode: bool = False, use_object_obs: bool = True,
                 gripper_types: str | list[str] = GRIPPER_NAME, controller_configs: dict | None = None,
                 camera_names: str | list[str] | tuple[str, ...] = ENDOSCOPE_CAMERAS,
                 camera_widths: int | list[int] | None = None, camera_heights: int | list[int] | None = None,
                 control_freq: float | None = None, horizon: int | None = None, hard_reset: bool = False,
                 render_camera: str | None = LEFT_CAMERA, initialization_noise: dict | None = None,
                 grasp_fraction_from_tip: float = TaskSpec.grasp_fraction_from_tip,
                 lift_height: float = TaskSpec.lift_height, release_after_s: float = TaskSpec.release_after_s,
                 reward_shaping: bool = False, reward_scale: float | None = 1.0, **kwargs: Any) -> None:
        cfg = sim_config if sim_config is not None else load_sim_config()
        self.sim_config = cfg
        if psm_params is None:
            psm_params = load_psm_params(cfg.arm.kinematics)
        self.psm_params = psm_params
        self.gap = JointGap.from_config(cfg.reality_gap, psm_params)
        self._build = ModelBuild(psm_params, cfg.arm, cfg.contact, self.gap.to_true(np.array(psm_params.q_home)),
                                 cfg.arm.jaw.initial_angle)
        self.crtk_mode = crtk_mode
        self.use_object_obs = use_object_obs
        self.task = TaskSpec(grasp_fraction_from_tip, lift_height, release_after_s, reward_shaping, reward_scale)
        self.task.check()
        self.reward_scale = reward_scale
        self.reward_shaping = reward_shaping
        control_freq = cfg.physics.control_rate if control_freq is None else control_freq
        self._check_control_freq(control_freq)
        if horizon is None:
            horizon = round(EPISODE_S * control_freq)
        if crtk_mode and kwargs.get("use_camera_obs", True):
            raise InvalidEnvArgument("use_camera_obs", True, "False with crtk_mode (SimWorld renders through "
                                     "sim_bridge.sim_camera)")
        lows = [j.lower for j in psm_params.joints] + [psm_params.jaw.lower]
        highs = [j.upper for j in psm_params.joints] + [psm_params.jaw.upper]
        self._action_low, self._action_high = float32_inward(np.array(lows), np.array(highs))
        self.action_targets = np.zeros(len(psm_params.joints) + 1)  # the servo targets (SimWorld writes them)
        self.layout: SceneLayout | None = None
        self.mj: MjHandles | None = None
        self.ids: BenchIds | None = None
        self.assistant: AssistantGrasper | None = None
        self._geometry = NeedleGeometry.from_config(cfg.needle)
        self._release = ReleaseRule(release_after_s, 1.0 / control_freq)
        self._cameras = CameraSensors(cfg.camera)
        with self._model_build():
            super().__init__(
                robots=robots, gripper_types=gripper_types,
                controller_configs=controller_configs if controller_configs is not None else controller_config(),
                camera_names=camera_names,
                camera_widths=cfg.camera.width if camera_widths is None else camera_widths,
                camera_heights=cfg.camera.height if camera_heights is None else camera_heights,
                control_freq=control_freq, horizon=horizon, hard_reset=hard_reset, render_camera=render_camera,
                initialization_noise=initialization_noise, **kwargs)

    def _check_control_freq(self, control_freq: float) -> None:
        # robosuite runs int(control_timestep / model_timestep) substeps: the period must be whole timesteps.
        n = (1.0 / control_freq) / self.sim_config.physics.timestep if control_freq > 0 else 0.0
        if n < 1.0 or int(n) != round(n) or abs(n - round(n)) > 1e-9:
            raise InvalidEnvArgument("control_freq", control_freq, "a rate whose period is a whole number "
                                     f"(>= 1) of physics timesteps ({self.sim_config.physics.timestep:g} s)")

    @contextlib.contextmanager
    def _model_build(self) -> Iterator[None]:
        """robosuite builds the robot models by class name and reads the timestep from its macros: make
        this env's build and timestep current while it loads a model."""
        saved = macros.SIMULATION_TIMESTEP
        macros.SIMULATION_TIMESTEP = self.sim_config.physics.timestep
        try:
            with building(self._build):
                yield
        finally:
            macros.SIMULATION_TIMESTEP = saved

    # --------------------------------------------------------------------------- model

    def _load_model(self) -> None:
        super()._load_model()
        robot_model = self.robots[0].robot_model
        T = self.sim_config.arm.T_world_rc
        root = robot_model._elements["root_body"]
        root.set("pos", " ".join(f"{v:.17g}" for v in T[:3, 3]))
        root.set("quat", " ".join(f"{v:.17g}" for v in quat_wxyz(T[:3, :3])))
        arena_xml, self.layout = arena_element(self.sim_config)
        arena = Arena(write_xml(arena_xml, "bench_arena"))
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot_model], mujoco_objects=[])

    def _initialize_sim(self, xml_string: str | None = None) -> None:
        super()._initialize_sim(xml_string)
        m = self.sim.model._model
        c = self.sim_config.contact
        m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if c.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
        m.opt.impratio = c.impratio
        m.opt.noslip_iterations = c.noslip_iterations
        # implicitfast: the servos' velocity feedback (kv) is integrated implicitly, stable at stiff gains.
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        m.opt.gravity[:] = self.sim_config.physics.gravity
        # Lighting: the endoscope's own spot light (scene.py) plus a uniform ambient term from the config;
        # MuJoCo's headlight adds no diffuse or specular light of its own (the scope's light does that).
        light = self.sim_config.camera.light
        m.vis.headlight.ambient[:] = light.ambient
        m.vis.headlight.diffuse[:] = 0.0
        m.vis.headlight.specular[:] = 0.0
        # MuJoCo's clip planes are relative to the model extent, which the parked boards inflate to ~12 m.
        m.vis.map.znear = CLIP_NEAR / m.stat.extent
        m.vis.map.zfar = CLIP_FAR / m.stat.extent
        # robosuite repaints every collision geom (group 0) in its debug colours and drops its material:
        # give the needle wire its steel material back and the jaw blades their steel colour.
        steel = m.mat("needle_steel").id
        needle = m.body(NEEDLE_BODY).id
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == needle and m.geom_group[g] == 0:
                m.geom_matid[g] = steel
                m.geom_rgba[g] = (0.5, 0.5, 0.5, 1.0)  # MuJoCo's default rgba: the material's colour shows
        gprefix = self.robots[0].gripper["right"].naming_prefix
        for name in JAW_GEOMS:
            m.geom(gprefix + name).rgba = JAW_RGBA_VALUES
        hide_collision_proxies(m)  # contact.tool_collisions: the proxies collide but are not drawn
        # A new model (first build or hard reset): new handles, ids, assistant and renderers.
        self._cameras.close()
        self.mj = MjHandles(m, self.sim.data._data)
        self.ids = None
        if self.layout is None:
            raise SimStateError("the env's model has no bench arena (PsmNeedleEnv builds its own in _load_model)")
        self.assistant = AssistantGrasper(self.mj, self.sim_config.grasper, self.layout.T_needle_grasper,
                                          self.layout.T_world_grasper0)

    def _setup_references(self) -> None:
        super()._setup_references()
        if self.ids is None and self.mj is not None:
            self.ids = self._resolve_ids(self.mj.model)

    def _resolve_ids(self, m: mujoco.MjModel) -> BenchIds:
        prefix = self.robots[0].robot_model.naming_prefix
        gprefix = self.robots[0].gripper["right"].naming_prefix
        names = [j.name for j in self._build.params.joints]  # the joints the robot model was generated from
        arm_joints = np.array([m.joint(prefix + n).id for n in names])
        jaw_joints = np.array([m.joint(gprefix + n).id for n in JAW_JOINTS])
        arm_ctrl = np.array([m.actuator(prefix + "servo_" + n).id for n in names])
        jaw_ctrl = int(m.actuator(gprefix + JAW_SERVO).id)
        needle_body = int(m.body(NEEDLE_BODY).id)
        # Servo gains as compiled: force = kp (ctrl - q) - kv qdot (MuJoCo stores -kp, -kv in biasprm).
        servos = np.r_[arm_ctrl, [jaw_ctrl]]
        return BenchIds(
            arm_qpos_adr=m.jnt_qposadr[arm_joints].copy(), arm_dof_adr=m.jnt_dofadr[arm_joints].copy(),
            arm_ctrl=arm_ctrl, jaw_qpos_adr=m.jnt_qposadr[jaw_joints].copy(),
            jaw_dof_adr=m.jnt_dofadr[jaw_joints].copy(), jaw_ctrl=jaw_ctrl,
            servo_kp=-m.actuator_biasprm[servos, 1].copy(), servo_kv=-m.actuator_biasprm[servos, 2].copy(),
            tip_site=int(m.site(prefix + TIP_SITE).id), grip_site=int(m.site(gprefix + GRIP_SITE).id),
            rcm_body=int(m.body(prefix + "base").id), needle_body=needle_body,
            needle_qpos_adr=int(m.jnt_qposadr[m.joint(NEEDLE_JOINT).id]),
            needle_dof_adr=int(m.jnt_dofadr[m.joint(NEEDLE_JOINT).id]),
            needle_geoms=frozenset(g for g in range(m.ngeom) if m.geom_bodyid[g] == needle_body),
            jaw_geoms=tuple(sorted(int(m.geom(gprefix + g).id) for g in JAW_GEOMS)),  # type: ignore[arg-type]
            grasper_body=int(m.body(GRASPER_BODY).id), weld_id=int(m.equality(ASSISTANT_WELD).id),
            tool_feature_bodies=tuple(int(m.body(prefix + link_body(f.link)).id)
                                      for f in self._build.params.tool_features),
        )

    def _reset_internal(self) -> None:
        super()._reset_internal()
        mj, ids, assistant = self._parts()
        d = mj.data
        T = self.sim_config.needle.T_world_needle
        d.qpos[ids.needle_qpos_adr:ids.needle_qpos_adr + 3] = T[:3, 3]
        d.qpos[ids.needle_qpos_adr + 3:ids.needle_qpos_adr + 7] = quat_wxyz(T[:3, :3])
        d.qvel[ids.needle_dof_adr:ids.needle_dof_adr + 6] = 0.0
        assistant.reset()  # the weld holds the needle, the grasper at its start pose
        self._release.reset()
        # Servos hold where the robot starts.
        self.action_targets[:-1] = d.qpos[ids.arm_qpos_adr]
        self.action_targets[-1] = d.qpos[ids.jaw_qpos_adr].sum()
        d.ctrl[ids.arm_ctrl] = self.action_targets[:-1]
        d.ctrl[ids.jaw_ctrl] = self.action_targets[-1]
        mujoco.mj_forward(mj.model, d)

    def _parts(self) -> tuple[MjHandles, BenchIds, AssistantGrasper]:
        if self.mj is None or self.ids is None or self.assistant is None:
            raise SimStateError("the env's model is not built yet (construct the env with robosuite.make)")
        return self.mj, self.ids, self.assistant

    def reset(self) -> OrderedDict:
        if not self.hard_reset:
            return super().reset()
        with self._model_build():
            return super().reset()

    # --------------------------------------------------------------------------- stepping

    @property
    def action_spec(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(low, high) of the 7 servo targets: the arm joints' ranges [rad, m], then the jaw's [rad],
        as float32 (Gymnasium's Box dtype), rounded inward (`float32_inward`)."""
        return self._action_low.astype(np.float32), self._action_high.astype(np.float32)

    def _pre_action(self, action: NDArray[np.float64], policy_step: bool = False) -> None:
        if policy_step:
            if not self.crtk_mode:
                action = self._checked_action(action)
                self._parts()[2].update(self.cur_time + self.control_timestep)
            d, ids = self.mj.data, self.ids  # type: ignore[union-attr]
            d.ctrl[ids.arm_ctrl] = action[:-1]  # type: ignore[union-attr]
            d.ctrl[ids.jaw_ctrl] = action[-1]  # type: ignore[union-attr]

    def _checked_action(self, action: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidCommand(f"action must be numeric, got {type(action).__name__}") from exc
        if a.shape != self._action_low.shape:
            raise InvalidCommand(f"action must have {self._action_low.size} values (6 joints, jaw), "
                                 f"got shape {np.shape(action)}")
        if not np.isfinite(a).all():
            raise InvalidCommand(f"action must be finite, got {a.tolist()}")
        return np.clip(a, self._action_low, self._action_high)

    def _post_action(self, action: NDArray[np.float64]) -> tuple[float, bool, dict]:
        if self.crtk_mode:
            return 0.0, False, {}
        _, _, assistant = self._parts()
        state = self.task_state()
        if assistant.is_holding and self._release.update(state.contacts):
            assistant.release(self.cur_time)
        reward, done, info = super()._post_action(action)
        info = {**info, "success": self._check_success(), "assistant_holding": assistant.is_holding}
        return reward, done, info

    # --------------------------------------------------------------------------- task

    def task_state(self) -> TaskState:
        """The TRUE state the reward and success read (`sim_bridge.needle_task`)."""
        mj, ids, assistant = self._parts()
        return read_task_state(mj, ids, self._geometry, self.task, float(self.sim_config.needle.T_world_needle[2, 3]),
                               assistant.is_holding)

    def reward(self, action: NDArray[np.float64] | None = None) -> float:
        return task_reward(self.task_state(), self.task)

    def _check_success(self) -> bool:
        return is_success(self.task_state(), self.task)

    # --------------------------------------------------------------------------- observations

    def _setup_observables(self) -> OrderedDict:
        if self.crtk_mode:
            return OrderedDict()
        observables = super()._setup_observables()  # the robot's proprioception, the camera images
        rate = min(self.sim_config.camera.rate, self.control_freq)
        for name in self.camera_names:
            if f"{name}_image" in observables:
                observables[f"{name}_image"].set_sampling_rate(rate)
        if self.use_object_obs:
            for name, s in object_sensors(self._parts, self.task_state).items():
                observables[name] = Observable(name=name, sensor=s, sampling_rate=self.control_freq)
        return observables

    def _create_camera_sensors(self, cam_name: str, cam_w: int, cam_h: int, cam_d: bool, cam_segs: object,
                               modality: str = "image") -> tuple[list, list]:
        """RGB only, rendered as `SimCamera` renders it (`sim_bridge.env_sensors.CameraSensors`)."""
        if cam_d or cam_segs is not None:
            raise InvalidEnvArgument("camera_depths/camera_segmentations", (cam_d, cam_segs),
                                     "False / None (PsmNeedleEnv renders RGB only)")
        step = -IMAGE_CONVENTION_MAPPING[macros.IMAGE_CONVENTION]  # the renderer gives the top row first
        rgb = self._cameras.rgb(lambda: self._parts()[0], cam_name, cam_w, cam_h, step, modality)
        return [rgb], [f"{cam_name}_image"]

    def _get_observations(self, force_update: bool = False) -> OrderedDict:
        if self.crtk_mode:
            return OrderedDict()
        return super()._get_observations(force_update)

    def close(self) -> None:
        self._cameras.close()
        super().close()


def float32_inward(low: NDArray[np.float64], high: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """`low`, `high` rounded inward to float32 values (returned as float64): bounds that Gymnasium's float32
    Box holds exactly keep every sample inside the joint ranges."""
    lo, hi = low.astype(np.float32), high.astype(np.float32)
    lo = np.where(lo < low, np.nextafter(lo, np.float32(np.inf)), lo)
    hi = np.where(hi > high, np.nextafter(hi, np.float32(-np.inf)), hi)
    return lo.astype(np.float64), hi.astype(np.float64)
