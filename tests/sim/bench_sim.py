"""Benchmark of the sim bench (not a test; run: MUJOCO_GL=egl .venv/bin/python tests/sim/bench_sim.py).

Prints medians: real-time factor of physics + robosuite stepping without rendering (free motion with
servo_jp streaming, and holding the needle in the jaws: 12 friction contacts), the time of a 640x480 stereo
render, and the MuJoCo-vs-planner FK agreement.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import math
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from planner.kinematics import PSM
from sim_bridge.psm_mjcf import TIP_SITE, standalone_xml
from sim_bridge.world import SimWorld
from tests.sim.helpers import scripted_grasp

WINDOW = 0.2  # [s] of sim time per timing sample
SAMPLES = 15


def rt_factor(world: SimWorld, stream: bool) -> list[float]:
    out = []
    q0 = world.arm.measured_js().position.copy()
    n = round(WINDOW / world.period)
    for _ in range(SAMPLES):
        t0 = time.perf_counter()
        for _ in range(n):
            if stream:
                q = q0.copy()
                q[0] = 0.1 * math.sin(2 * math.pi * world.time)
                world.arm.servo_jp(q)
            world.tick()
        out.append(WINDOW / (time.perf_counter() - t0))
    return out


def main() -> None:
    with SimWorld() as w:
        free = rt_factor(w, stream=True)
        w.reset()
        scripted_grasp(w, 0.4, lift=0.0, hold=0.0)
        hold = rt_factor(w, stream=False)
        w.reset()
        cam = w.camera
        cam.capture_now()  # EGL start-up
        renders = []
        for _ in range(20):
            t0 = time.perf_counter()
            cam.capture_now(apply_faults=False)
            renders.append(time.perf_counter() - t0)
        w.reset()
        t0 = time.perf_counter()
        w.run_for(2.0)  # 2 s of sim time with the camera streaming at 25 Hz
        streaming = 2.0 / (time.perf_counter() - t0)
        params, cfg = w.params, w.cfg
    m = mujoco.MjModel.from_xml_string(standalone_xml(params, cfg.arm, cfg.contact))
    d = mujoco.MjData(m)
    psm = PSM.default()
    rng = np.random.default_rng(0)
    worst_p = worst_r = 0.0
    for _ in range(1000):
        q = rng.uniform(psm.lower, psm.upper)
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        T = psm.fk(q)
        worst_p = max(worst_p, float(np.abs(d.site_xpos[m.site(TIP_SITE).id] - T[:3, 3]).max()))
        worst_r = max(worst_r, float(np.abs(d.site_xmat[m.site(TIP_SITE).id].reshape(3, 3) - T[:3, :3]).max()))
    print(f"timestep {cfg.physics.timestep * 1e3:g} ms, control {cfg.physics.control_rate:g} Hz")
    print(f"real-time factor, free motion, servo_jp streaming: median {statistics.median(free):.1f}x "
          f"(min {min(free):.1f}, max {max(free):.1f})")
    print(f"real-time factor, needle held in the jaws:        median {statistics.median(hold):.1f}x "
          f"(min {min(hold):.1f}, max {max(hold):.1f})")
    print(f"640x480 stereo pair render: median {statistics.median(renders) * 1e3:.1f} ms")
    print(f"real-time factor with the camera streaming at 25 Hz: {streaming:.2f}x")
    print(f"FK agreement over 1000 random configurations: {worst_p:.2e} m, {worst_r:.2e} (rotation entries)")


if __name__ == "__main__":
    main()
