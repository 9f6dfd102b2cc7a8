"""Control laws for the PSM: the PBVS error, a joint-velocity MPC (CasADi + OSQP) and the DLS baseline.

``make_controller("mpc" | "dls", config, psm)`` returns either behind the same `Controller` interface.
"""

from __future__ import annotations

from typing import Literal

from planner.errors import ConfigError
from planner.kinematics import PSM
from servo.config import ServoConfig
from servo.controller import Controller


def make_controller(kind: Literal["mpc", "dls"], config: ServoConfig | None = None,
                    psm: PSM | None = None) -> Controller:
    """The MPC or the DLS controller, configured alike (same limits, safety filter and bandwidth)."""
    from servo.dls import DLSController
    from servo.mpc import MPCController

    classes: dict[str, type[Controller]] = {"mpc": MPCController, "dls": DLSController}
    if kind not in classes:
        raise ConfigError("controller", kind, f"one of {sorted(classes)}")
    return classes[kind](psm or PSM.default(), config or ServoConfig())
