"""Offscreen rendering of the stereo endoscope with MuJoCo's `Renderer` (EGL on these machines).

`StereoRenderer` renders the left and right cameras of the current state into two (H, W, 3) uint8 RGB
arrays, top row first. Only the collision (0) and visual (1) geom groups are drawn: sites and robosuite's
helper geoms (group 2) stay hidden. Close it explicitly (EGL teardown at interpreter exit is noisy).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from numpy.typing import NDArray

from sim_bridge.errors import RenderError

VISIBLE_GEOM_GROUPS = (1, 1, 0, 0, 0, 0)


class StereoRenderer:
    def __init__(self, model: mujoco.MjModel, width: int, height: int, cameras: tuple[str, str],
                 msaa_samples: int = 4, shadows: bool = True) -> None:
        model.vis.quality.offsamples = msaa_samples
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        try:
            self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height=height, width=width)
        except Exception as exc:  # mujoco raises several types when no GL context can be made
            raise RenderError(
                f"could not create an offscreen OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): "
                f"{exc}. Set MUJOCO_GL=egl BEFORE mujoco is first imported in the process (export it in the "
                "shell, or import sim_bridge before mujoco: sim_bridge sets it when unset), and make sure an "
                "EGL driver (e.g. Mesa's software EGL) is installed."
            ) from exc
        if not shadows:  # the scene's flags persist across update_scene calls
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._cameras = cameras
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = VISIBLE_GEOM_GROUPS
        self._option.sitegroup[:] = 0
        self.width, self.height = width, height

    def render(self, data: mujoco.MjData, camera: str) -> NDArray[np.uint8]:
        if self._renderer is None:
            raise RenderError("the renderer is closed")
        self._renderer.update_scene(data, camera=camera, scene_option=self._option)
        return self._renderer.render().copy()

    def render_pair(self, data: mujoco.MjData) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        return self.render(data, self._cameras[0]), self.render(data, self._cameras[1])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
