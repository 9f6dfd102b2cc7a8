"""`PsmNeedleEnv`: the robosuite environment of the bench (a `ManipulationEnv` with the `DvrkPsm` robot).

The action of one `step` is 7 servo targets in TRUE joint coordinates: the 6 arm joints [rad, m] and the
jaw angle [rad]. robosuite runs ``control_timestep / model_timestep`` physics substeps per step; the
targets are written to the MuJoCo position servos once per step (`_pre_action` does nothing on the other
substeps), so the per-substep Python work is robosuite's loop only. No observables are registered: the
arm and camera interfaces read the state they are allowed to read (`sim_bridge.sim_arm`,
`sim_bridge.sim_camera`); the ground truth is separate (`sim_bridge.ground_truth`).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import Arena
from robosuite.models.tasks import ManipulationTask

from planner.frames import quat_wxyz
from sim_bridge.config import SimConfig
from sim_bridge.grasper import ASSISTANT_WELD, GRASPER_BODY
from sim_bridge.needle import NEEDLE_BODY, NEEDLE_JOINT
from sim_bridge.psm_mjcf import JAW_GEOMS, JAW_JOINTS, JAW_RGBA, JAW_SERVO, TIP_SITE
from sim_bridge.robosuite_models import write_xml
from sim_bridge.scene import CLIP_FAR, CLIP_NEAR, SceneLayout, arena_element

ENV_NAME = "PsmNeedleEnv"
JAW_RGBA_VALUES = tuple(float(v) for v in JAW_RGBA.split())


class PsmNeedleEnv(ManipulationEnv):
    """The PSM, the needle, the assistant's grasper, the /ws boards and the stereo endoscope."""

    def __init__(self, robots: str, sim_config: SimConfig, arm_joint_names: tuple[str, ...],
                 **kwargs: Any) -> None:
        self.sim_config = sim_config
        self.arm_joint_names = arm_joint_names
        self.layout: SceneLayout | None = None
        self.action_targets = np.zeros(len(arm_joint_names) + 1)
        super().__init__(robots=robots, **kwargs)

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

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.sim.model._model
        prefix = self.robots[0].robot_model.naming_prefix
        gprefix = self.robots[0].gripper["right"].naming_prefix
        self.arm_joint_ids = np.array([m.joint(prefix + n).id for n in self.arm_joint_names])
        self.arm_qpos_adr = m.jnt_qposadr[self.arm_joint_ids].copy()
        self.arm_dof_adr = m.jnt_dofadr[self.arm_joint_ids].copy()
        self.arm_ctrl = np.array([m.actuator(prefix + "servo_" + n).id for n in self.arm_joint_names])
        self.jaw_joint_ids = np.array([m.joint(gprefix + n).id for n in JAW_JOINTS])
        self.jaw_qpos_adr = m.jnt_qposadr[self.jaw_joint_ids].copy()
        self.jaw_dof_adr = m.jnt_dofadr[self.jaw_joint_ids].copy()
        self.jaw_ctrl = m.actuator(gprefix + JAW_SERVO).id
        self.tip_site = m.site(prefix + TIP_SITE).id
        self.rcm_body = m.body(prefix + "base").id
        self.needle_body = m.body(NEEDLE_BODY).id
        self.needle_qpos_adr = int(m.jnt_qposadr[m.joint(NEEDLE_JOINT).id])
        self.needle_dof_adr = int(m.jnt_dofadr[m.joint(NEEDLE_JOINT).id])
        self.grasper_body = m.body(GRASPER_BODY).id
        self.weld_id = m.equality(ASSISTANT_WELD).id
        # Servo gains as compiled: force = kp (ctrl - q) - kv qdot (MuJoCo stores -kp, -kv in biasprm).
        ids = np.r_[self.arm_ctrl, [self.jaw_ctrl]]
        self.servo_kp = -m.actuator_biasprm[ids, 1].copy()
        self.servo_kv = -m.actuator_biasprm[ids, 2].copy()

    def _setup_observables(self) -> OrderedDict:
        return OrderedDict()

    def _reset_internal(self) -> None:
        super()._reset_internal()
        d = self.sim.data._data
        m = self.sim.model._model
        T = self.sim_config.needle.T_world_needle
        d.qpos[self.needle_qpos_adr:self.needle_qpos_adr + 3] = T[:3, 3]
        d.qpos[self.needle_qpos_adr + 3:self.needle_qpos_adr + 7] = quat_wxyz(T[:3, :3])
        d.qvel[self.needle_dof_adr:self.needle_dof_adr + 6] = 0.0
        d.eq_active[self.weld_id] = 1
        mocap = m.body_mocapid[self.grasper_body]
        assert self.layout is not None
        d.mocap_pos[mocap] = self.layout.T_world_grasper0[:3, 3]
        d.mocap_quat[mocap] = quat_wxyz(self.layout.T_world_grasper0[:3, :3])
        # Servos hold where the robot starts.
        self.action_targets[:-1] = d.qpos[self.arm_qpos_adr]
        self.action_targets[-1] = d.qpos[self.jaw_qpos_adr].sum()
        d.ctrl[self.arm_ctrl] = self.action_targets[:-1]
        d.ctrl[self.jaw_ctrl] = self.action_targets[-1]
        mujoco.mj_forward(m, d)

    # --------------------------------------------------------------------------- stepping

    def _pre_action(self, action: NDArray[np.float64], policy_step: bool = False) -> None:
        if policy_step:
            d = self.sim.data._data
            d.ctrl[self.arm_ctrl] = action[:-1]
            d.ctrl[self.jaw_ctrl] = action[-1]

    def _post_action(self, action: NDArray[np.float64]) -> tuple[float, bool, dict]:
        return 0.0, False, {}

    def reward(self, action: NDArray[np.float64] | None = None) -> float:
        return 0.0

    def _check_success(self) -> bool:
        return False

    def _get_observations(self, force_update: bool = False) -> OrderedDict:
        return OrderedDict()
