"""A Pinocchio model of the PSM, built in code from `PSMParams` (no URDF round trip).

Each MDH link becomes a fixed placement ``Rx(alpha) Tx(a) Rz(offset) Tz(D)`` (revolute) or
``Rx(alpha) Tx(a) Tz(D + offset)`` (prismatic), followed by a z-axis joint. The tool tip is an
operational frame on the last joint with rotation ``R_6_tip``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from planner.mdh import link_entries
from planner.psm_params import JointType, PSMParams

TIP_FRAME = "tool_tip"


@dataclass(frozen=True)
class PinocchioPSM:
    """A Pinocchio model, its data, and the id of the tool-tip frame."""

    model: pin.Model
    data: pin.Data
    tip_frame_id: int


def build_model(params: PSMParams) -> PinocchioPSM:
    model = pin.Model()
    model.name = params.name
    parent = 0
    for spec in params.joints:
        placement = pin.SE3(np.array(link_entries(spec, 0.0, math.sin, math.cos)))
        joint = pin.JointModelRZ() if spec.type is JointType.REVOLUTE else pin.JointModelPZ()
        parent = model.addJoint(parent, joint, placement, spec.name)
    model.lowerPositionLimit = np.array([j.lower for j in params.joints])
    model.upperPositionLimit = np.array([j.upper for j in params.joints])
    model.velocityLimit = np.array([j.max_velocity for j in params.joints])
    tip = pin.Frame(TIP_FRAME, parent, pin.SE3(params.R_6_tip, np.zeros(3)), pin.FrameType.OP_FRAME)
    frame_id = model.addFrame(tip)
    return PinocchioPSM(model=model, data=model.createData(), tip_frame_id=frame_id)
