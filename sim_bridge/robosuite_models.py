"""robosuite registration of the dVRK PSM (robot model `DvrkPsm`) and its jaws (gripper model `PsmJaws`).

Recipe: docs/stack.md. robosuite builds robot and gripper models by registered class name
with only an ``idn`` argument, so the MJCF they load is GENERATED from the `ModelBuild` that is current
(`building`), or from the default configs when none is. Each build writes its XML into a private temporary
directory. The arm's actuators are MuJoCo position servos (not robosuite's torque controllers): the
per-substep work stays in C; `sim_bridge.env.PsmNeedleEnv` writes their targets once per control tick.
"""

from __future__ import annotations

import contextlib
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from robosuite.models.grippers import GripperModel, register_gripper
from robosuite.models.robots import ManipulatorModel
from robosuite.robots import register_robot_class

from planner.psm_params import PSMParams, load_psm_params
from sim_bridge.config import ArmConfig, ContactConfig, load_sim_config
from sim_bridge.psm_mjcf import JAW_GEOMS, arm_element, jaw_element, to_string

ROBOT_NAME = "DvrkPsm"
GRIPPER_NAME = "PsmJaws"


@dataclass(frozen=True)
class ModelBuild:
    """What the generated robot and gripper MJCF are made from."""

    params: PSMParams
    arm: ArmConfig
    contact: ContactConfig
    q_init: NDArray[np.float64]  # [rad, m] TRUE joint positions at reset
    jaw_init: float  # [rad] jaw opening at reset


_current: ModelBuild | None = None
_tmp = tempfile.TemporaryDirectory(prefix="sim_bridge_mjcf_")


def _default_build() -> ModelBuild:
    cfg = load_sim_config()
    params = load_psm_params(cfg.arm.kinematics)
    return ModelBuild(params, cfg.arm, cfg.contact, np.array(params.q_home), cfg.arm.jaw.initial_angle)


def current_build() -> ModelBuild:
    return _current if _current is not None else _default_build()


@contextlib.contextmanager
def building(build: ModelBuild) -> Iterator[None]:
    """Make `build` the source of the generated MJCF while robosuite constructs its models."""
    global _current
    previous, _current = _current, build
    try:
        yield
    finally:
        _current = previous


def write_xml(root: ET.Element, stem: str) -> str:
    """Write generated MJCF to the private temp dir; returns the path robosuite wants."""
    path = Path(tempfile.mkstemp(prefix=f"{stem}_", suffix=".xml", dir=_tmp.name)[1])
    path.write_text(to_string(root))
    return str(path)


@register_robot_class("FixedBaseRobot")
class DvrkPsm(ManipulatorModel):
    """The dVRK Classic PSM with the Large Needle Driver; base body at the RCM."""

    arms = ["right"]  # noqa: RUF012  (robosuite's class attribute)

    def __init__(self, idn: int | str = 0) -> None:
        build = current_build()
        self._q_init = np.array(build.q_init, dtype=np.float64)
        super().__init__(write_xml(arm_element(build.params, build.arm, build.contact), "dvrk_psm"), idn=idn)

    @property
    def default_base(self) -> str:
        return "NullMount"

    @property
    def default_gripper(self) -> dict[str, str]:
        return {"right": GRIPPER_NAME}

    @property
    def default_controller_config(self) -> dict[str, str]:
        return {"right": "default_panda"}  # unused: PsmNeedleEnv drives the position servos itself

    @property
    def init_qpos(self) -> NDArray[np.float64]:
        return self._q_init

    @property
    def base_xpos_offset(self) -> dict[str, object]:
        return {"bins": (0.0, 0.0, 0.0), "empty": (0.0, 0.0, 0.0), "table": lambda table_length: (0.0, 0.0, 0.0)}

    @property
    def top_offset(self) -> NDArray[np.float64]:
        return np.zeros(3)

    @property
    def _horizontal_radius(self) -> float:
        return 0.05

    @property
    def arm_type(self) -> str:
        return "single"


@register_gripper
class PsmJaws(GripperModel):
    """The two jaw blades of the Large Needle Driver; one action: the jaw opening angle [rad]."""

    def __init__(self, idn: int | str = 0) -> None:
        build = current_build()
        self._jaw_init = build.jaw_init
        super().__init__(write_xml(jaw_element(build.params, build.arm.jaw, build.contact), "psm_jaws"), idn=idn)

    def format_action(self, action: NDArray[np.float64]) -> NDArray[np.float64]:
        """The jaw angle [rad] is the target of the jaw tendon's servo."""
        return np.array([action[0]])

    @property
    def init_qpos(self) -> NDArray[np.float64]:
        return np.array([0.5 * self._jaw_init, 0.5 * self._jaw_init])

    @property
    def dof(self) -> int:
        return 1

    @property
    def _important_geoms(self) -> dict[str, list[str]]:
        a, b = JAW_GEOMS
        return {"left_finger": [a], "right_finger": [b], "left_fingerpad": [a], "right_fingerpad": [b]}


def controller_config() -> dict[str, object]:
    """A BASIC composite controller config, in the form `robosuite.load_composite_controller_config`
    returns (arms flattened into body_parts). robosuite constructs it; PsmNeedleEnv never runs it."""
    return {
        "type": "BASIC",
        "body_parts": {
            "right": {
                "type": "JOINT_POSITION", "input_max": 1, "input_min": -1, "output_max": 0.05,
                "output_min": -0.05, "kp": 50, "damping_ratio": 1, "impedance_mode": "fixed",
                "kp_limits": [0, 300], "damping_ratio_limits": [0, 10], "qpos_limits": None,
                "interpolation": None, "ramp_ratio": 0.2, "gripper": {"type": "GRIP"},
            }
        },
    }
