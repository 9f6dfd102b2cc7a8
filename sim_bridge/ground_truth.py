"""Ground truth of the simulated world, FOR SCORING ONLY (experiments), never for the control loop.

Everything here is TRUE: the real RCM placement, the real tip pose (from the MuJoCo chain at the true
joints), the needle's pose, the true camera model and the calibration boards' poses.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from planner.frames import apply, inverse, transform
from planner.tool_features import ToolFeature
from sim_bridge.camera_model import StereoRig
from sim_bridge.config import SimConfig
from sim_bridge.contacts import ContactLog, ContactSummary, jaw_needle_contacts
from sim_bridge.errors import InvalidCommand, SimStateError
from sim_bridge.grasper import AssistantGrasper
from sim_bridge.handles import BenchIds, KinematicsSync, MjHandles, SimTime
from sim_bridge.needle import NeedleGeometry
from sim_bridge.scene import EXTRINSIC_BOARD, STEREO_BOARD

Array = NDArray[np.float64]


class GroundTruth:
    """Reads the TRUE state through the MuJoCo handles, refreshing the kinematics first (`kinematics`)."""

    def __init__(self, mj: MjHandles, ids: BenchIds, kinematics: KinematicsSync, cfg: SimConfig,
                 grasper: AssistantGrasper, clock: SimTime, contacts: ContactLog | None = None,
                 tool_features: tuple[ToolFeature, ...] = ()) -> None:
        """`tool_features`: the kinematic config's (`PSMParams.tool_features`), in the order of
        ``ids.tool_feature_bodies``."""
        self._mj = mj
        self._ids = ids
        self._kinematics = kinematics
        self._grasper = grasper
        self._clock = clock
        self._contacts = contacts
        self.needle_geometry = NeedleGeometry.from_config(cfg.needle)
        self.rig: StereoRig = StereoRig.from_config(cfg.camera)
        self.T_world_ws: Array = cfg.workspace.T_world_ws.copy()
        if len(tool_features) != len(ids.tool_feature_bodies):
            raise SimStateError(f"{len(tool_features)} tool features for {len(ids.tool_feature_bodies)} resolved "
                                "link bodies: expected the features of the PSM params the env was built from")
        self.tool_feature_names: tuple[str, ...] = tuple(f.name for f in tool_features)
        self._feature_centres = [f.centre_m for f in tool_features]
        self._board_bodies = {"stereo": mj.model.body(STEREO_BOARD).id, "extrinsic": mj.model.body(EXTRINSIC_BOARD).id}

    @property
    def _d(self) -> mujoco.MjData:
        self._kinematics.sync()
        return self._mj.data

    def _body(self, body_id: int) -> Array:
        d = self._d
        return transform(d.xmat[body_id].reshape(3, 3).copy(), d.xpos[body_id].copy())

    def time(self) -> float:
        return self._clock.now()

    def T_world_rc(self) -> Array:
        return self._body(self._ids.rcm_body)

    def T_world_tip(self) -> Array:
        d, s = self._d, self._ids.tip_site
        return transform(d.site_xmat[s].reshape(3, 3).copy(), d.site_xpos[s].copy())

    def T_rc_tip(self) -> Array:
        return inverse(self.T_world_rc()) @ self.T_world_tip()

    def T_rc_ws(self) -> Array:
        """The paper's ^{rc}T_{ws}, true."""
        return inverse(self.T_world_rc()) @ self.T_world_ws

    def q_true(self) -> Array:
        return self._d.qpos[self._ids.arm_qpos_adr].copy()

    def jaw_angle(self) -> float:
        return float(self._d.qpos[self._ids.jaw_qpos_adr].sum())

    def T_world_needle(self) -> Array:
        return self._body(self._ids.needle_body)

    def T_tip_needle(self) -> Array:
        return inverse(self.T_world_tip()) @ self.T_world_needle()

    def marker_points_world(self) -> Array:
        """(3, 3) marker centres [m] in the world, tip-side first."""
        T = self.T_world_needle()
        return (T[:3, :3] @ self.needle_geometry.marker_points().T).T + T[:3, 3]

    def marker_pixels(self, side: str) -> Array:
        """(3, 2) true projections of the marker centres in the `side` image [px]."""
        return self.rig.project(self.marker_points_world(), side)[0]

    def tool_feature_points_world(self) -> Array:
        """(m, 3) TRUE centres [m] of the tool features (`tool_feature_names` order) in the world, from the
        link bodies' poses: the true joints, so the reality gap is in them; (0, 3) without features."""
        out = np.empty((len(self._feature_centres), 3))
        for k, (body, c) in enumerate(zip(self._ids.tool_feature_bodies, self._feature_centres, strict=True)):
            out[k] = apply(self._body(body), c)
        return out

    def T_world_camera(self, side: str) -> Array:
        return self.rig.T_world_left if side == "left" else self.rig.T_world_right

    def assistant_holding(self) -> bool:
        return self._grasper.is_holding

    def jaw_needle_contacts(self) -> tuple[int, int]:
        """Number of active contacts between the needle and (blade a, blade b)."""
        return jaw_needle_contacts(self._d, self._ids)

    def unplanned_contacts(self) -> ContactSummary:
        """Every contact since the reset other than the grasp and the assistant's hold (`ContactLog`)."""
        return self._contacts.summary() if self._contacts is not None else ContactSummary(0, 0.0, ())

    def T_world_board(self, kind: str) -> Array:
        """The pose of the calibration board `kind` ("stereo" or "extrinsic")."""
        body = self._board_bodies.get(kind)
        if body is None:
            raise InvalidCommand(f"calibration board kind {kind!r}: expected one of {sorted(self._board_bodies)}")
        return self._body(body)
