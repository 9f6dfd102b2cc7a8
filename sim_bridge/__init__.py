"""sim_bridge: the simulated bench (robosuite + MuJoCo) behind arm and camera interfaces.

Two faces of one physics:
- `sim_bridge.world.SimWorld` builds the bench for the closed loop, which sees only `arm`, `camera`,
  `clock` (`sim_bridge.interfaces`, CRTK names); `ground_truth` is for scoring only.
- `sim_bridge.env.PsmNeedleEnv` is the same scene as a standard robosuite env (``robosuite.make``,
  ``GymWrapper``), for users who train or script their own policies on this physics.

Modules:
- composition: world (SimWorld wires the parts), handles (the narrow handles each part takes);
- the robosuite env: env, env_sensors, needle_task (reward and success), robosuite_models (DvrkPsm,
  PsmJaws), _robosuite;
- the generated MJCF: psm_mjcf, scene, needle, grasper (the assistant);
- behind the interfaces: sim_arm, trajectory, sim_camera, rendering, camera_model, reality_gap;
- ground truth and scoring: ground_truth, contacts, grasp_eval, calibration_scene;
- config, errors.

Offscreen rendering uses EGL unless MUJOCO_GL is already set.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
