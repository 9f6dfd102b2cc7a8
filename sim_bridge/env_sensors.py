"""The sensors of `PsmNeedleEnv`'s robosuite face: the TRUE needle state and the endoscope images.

Object sensors (robosuite modality ``object``, world frame [m], quaternions xyzw as robosuite's own
observables give them) read privileged ground truth: a policy trained on them has no counterpart on the
robot. Camera sensors render like `sim_bridge.sim_camera.SimCamera` (geom groups 0 and 1, the config's
MSAA and shadows, no faults); robosuite's own renderer would hide the needle wire, a collision geom.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray
from robosuite.utils.observables import sensor

from sim_bridge.config import CameraConfig
from sim_bridge.contacts import jaw_needle_contacts
from sim_bridge.errors import InvalidEnvArgument
from sim_bridge.grasper import AssistantGrasper
from sim_bridge.handles import BenchIds, MjHandles
from sim_bridge.needle_task import TaskState
from sim_bridge.rendering import StereoRenderer
from sim_bridge.scene import LEFT_CAMERA, RIGHT_CAMERA

OBJECT_MODALITY = "object"
ENDOSCOPE_CAMERAS = (LEFT_CAMERA, RIGHT_CAMERA)

Parts = Callable[[], tuple[MjHandles, BenchIds, AssistantGrasper]]
Sensor = Callable[[dict], NDArray]


def object_sensors(parts: Parts, task_state: Callable[[], TaskState]) -> dict[str, Sensor]:
    """Needle pose, grasp point, jaws-to-grasp-point vector, the assistant's hold, jaw contacts.

    `parts` gives the env's current handles (they change on a hard reset), `task_state` its task reading."""

    @sensor(modality=OBJECT_MODALITY)
    def needle_pos(obs_cache: dict) -> NDArray[np.float64]:
        mj, ids, _ = parts()
        return mj.data.xpos[ids.needle_body].copy()

    @sensor(modality=OBJECT_MODALITY)
    def needle_quat(obs_cache: dict) -> NDArray[np.float64]:
        mj, ids, _ = parts()
        w, x, y, z = mj.data.xquat[ids.needle_body]
        return np.array([x, y, z, w])

    @sensor(modality=OBJECT_MODALITY)
    def grasp_point_pos(obs_cache: dict) -> NDArray[np.float64]:
        state = task_state()
        obs_cache["gripper_to_grasp_point"] = state.grip_to_grasp_point_world
        return state.grasp_point_world

    @sensor(modality=OBJECT_MODALITY)
    def gripper_to_grasp_point(obs_cache: dict) -> NDArray[np.float64]:
        cached = obs_cache.get("gripper_to_grasp_point")  # grasp_point_pos fills it, updated just before
        return cached if cached is not None else task_state().grip_to_grasp_point_world

    @sensor(modality=OBJECT_MODALITY)
    def assistant_holding(obs_cache: dict) -> NDArray[np.float64]:
        return np.array([float(parts()[2].is_holding)])

    @sensor(modality=OBJECT_MODALITY)
    def jaw_contacts(obs_cache: dict) -> NDArray[np.float64]:
        mj, ids, _ = parts()
        return np.array(jaw_needle_contacts(mj.data, ids), dtype=np.float64)

    sensors = (needle_pos, needle_quat, grasp_point_pos, gripper_to_grasp_point, assistant_holding, jaw_contacts)
    return {s.__name__: s for s in sensors}


class CameraSensors:
    """RGB sensors of the scene's cameras, one renderer per image size. `close` when the model changes."""

    def __init__(self, cfg: CameraConfig) -> None:
        self._cfg = cfg
        self._renderers: dict[tuple[int, int], StereoRenderer] = {}

    def rgb(self, mj_of: Callable[[], MjHandles], camera: str, width: int, height: int, row_step: int,
            modality: str) -> Sensor:
        """The sensor of `camera` at `width` x `height` [px]; rows top first if `row_step` is 1, bottom first
        if -1 (robosuite's ``opengl`` convention)."""
        model = mj_of().model
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise InvalidEnvArgument("camera_names", camera, f"cameras of this scene, e.g. {list(ENDOSCOPE_CAMERAS)}")

        @sensor(modality=modality)
        def camera_rgb(obs_cache: dict) -> NDArray[np.uint8]:
            mj = mj_of()
            return self._renderer(mj.model, width, height).render(mj.data, camera)[::row_step]

        return camera_rgb

    def _renderer(self, model: mujoco.MjModel, width: int, height: int) -> StereoRenderer:
        r = self._renderers.get((width, height))
        if r is None:
            r = StereoRenderer(model, width, height, ENDOSCOPE_CAMERAS, self._cfg.msaa_samples, self._cfg.shadows)
            self._renderers[(width, height)] = r
        return r

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
