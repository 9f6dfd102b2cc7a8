"""The reality gap's tool-tip error over a workspace grid, without the physics (docs/reality-gap.md, "Presets").

At each configuration the arm arrives at rest on the command from a random direction per joint (the
backlash and the stop-short then sit on a random side, as after an arbitrary path). The servos are taken
as settled on their targets, so the TRUE joints are `GapDynamics.true_joints`. Returned: the nominal tip of
the command, the nominal tip of the measured joints and the TRUE tip, in the RCM frame. The calibration
job fits rigid transforms to these (`experiments.calibration_geometry.gap_grid_report`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.frames import inverse
from planner.kinematics import PSM
from sim_bridge.config import SimConfig
from sim_bridge.gap_model import GapDynamics
from sim_bridge.reality_gap import JointGap

Array = NDArray[np.float64]

# The workspace patch of the paper's Table I (the feasibility study in docs/reality-gap.md): yaw and pitch
# +-14 deg, insertion 130-170 mm, wrist +-40 deg.
PATCH_YAW_PITCH_RAD = math.radians(14.0)
PATCH_INSERTION_M = (0.130, 0.170)
PATCH_WRIST_RAD = math.radians(40.0)


@dataclass(frozen=True)
class GapGrid:
    """Tool tips (N, 3) [m] in /rc at N configurations."""

    q_command: Array  # (N, 6)
    tip_command: Array  # nominal FK of the command
    tip_measured: Array  # nominal FK of the measured joints (what `measured_cp` reports)
    tip_true: Array  # the TRUE tip


def workspace_grid(n: int, seed: int) -> Array:
    """`n` random configurations (n, 6) over the Table I patch (tool roll 0), from `seed`."""
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 6))
    q[:, :2] = rng.uniform(-PATCH_YAW_PITCH_RAD, PATCH_YAW_PITCH_RAD, (n, 2))
    q[:, 2] = rng.uniform(*PATCH_INSERTION_M, n)
    q[:, 4:] = rng.uniform(-PATCH_WRIST_RAD, PATCH_WRIST_RAD, (n, 2))
    return q


def gap_grid(cfg: SimConfig, psm: PSM, q_command: Array, seed: int, episode_seed: int | None = None,
             grip_load: float = 0.0) -> GapGrid:
    """The tips at each command of `q_command` (N, 6) under `cfg`'s reality gap, one episode (its random
    offsets drawn from `episode_seed`), each approached from random directions drawn from `seed`."""
    static = JointGap.from_config(cfg.reality_gap, psm.params)
    g_rc = inverse(cfg.arm.T_world_rc)[:3, :3] @ np.array(cfg.physics.gravity)
    dyn = GapDynamics(cfg.reality_gap, static, psm, g_rc)
    rng = np.random.default_rng(seed)
    q_command = np.asarray(q_command, dtype=np.float64)
    dyn.reset(q_command[0], episode_seed)
    tips = np.empty((3, len(q_command), 3))
    for i, c in enumerate(q_command):
        dyn.approach(c, rng.choice([-1.0, 1.0], size=len(c)))
        q_true = dyn.true_joints(grip_load)
        q_meas = dyn.measured(q_true, grip_load)
        for k, q in enumerate((c, q_meas, q_true)):
            tips[k, i] = psm.fk(q)[:3, 3]
    return GapGrid(q_command, tips[0], tips[1], tips[2])
