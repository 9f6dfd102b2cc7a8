"""sim_bridge: the simulated bench (robosuite + MuJoCo) behind arm and camera interfaces.

Import `sim_bridge.world.SimWorld` to build it; the control loop sees only `arm`, `camera`, `clock`
(`sim_bridge.interfaces`). Offscreen rendering uses EGL unless MUJOCO_GL is already set.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
