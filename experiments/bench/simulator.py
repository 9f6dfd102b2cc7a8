"""Bench items of the simulated bench (sim_bridge): one control tick without rendering, one stereo render.

Both use one `SimWorld` built from configs/sim_default.yaml. `sim_step` is timed first, while the world
has no camera (a camera, once touched, renders at its 25 Hz inside `tick`); `stereo_render_640x480`
then creates the camera and renders on demand. The world is closed once the group is timed (the
render item's `finish`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiments.bench.item import Item

# The streamed motion of `sim_step`: outer yaw +-0.1 rad at 1 Hz about home, a slow sweep that keeps
# the arm clear of the needle and the boards (no contacts: free motion, as while following).
SWEEP_RAD = 0.1
SWEEP_HZ = 1.0


def simulator_items(n_renders: int, sim_config: str | None = None) -> list[Item]:
    """`sim_step` and `stereo_render_640x480` (at most `n_renders` timed renders) on one world (see the
    module docstring)."""
    from sim_bridge.world import SimWorld

    world = SimWorld(sim_config)
    period = world.period  # [s] 1 / physics.control_rate
    q0 = world.arm.measured_js().position.copy()
    q = q0.copy()

    def tick(i: int) -> None:
        q[0] = q0[0] + SWEEP_RAD * math.sin(2.0 * math.pi * SWEEP_HZ * world.time)
        world.arm.servo_jp(q)
        world.tick()

    def rt_factor(samples_ms: NDArray[np.float64]) -> dict[str, Any]:
        median_s = float(np.median(samples_ms)) * 1e-3
        return {"period_ms": period * 1e3, "real_time_factor": period / median_s,
                "physics_steps_per_tick": round(period / world.cfg.physics.timestep), "camera_rendering": False}

    sim = Item("sim_step", f"one {period * 1e3:g} ms control tick of the MuJoCo/robosuite world, servo_jp "
               "streaming, no rendering", tick, unit="ms", extra=rt_factor)

    def render(i: int) -> None:
        world.camera.capture_now(apply_faults=False)

    cam = world.cfg.camera
    size = f"{cam.width}x{cam.height}"
    render_item = Item(f"stereo_render_{size}", f"one stereo pair render ({size}, msaa {cam.msaa_samples}, "
                       "EGL), SimCamera.capture_now", render, unit="ms", max_n=n_renders, finish=world.close)
    return [sim, render_item]
