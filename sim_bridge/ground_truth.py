"""Ground truth of the simulated world, FOR SCORING ONLY (experiments), never for the control loop.

Everything here is TRUE: the real RCM placement, the real tip pose (from the MuJoCo chain at the true
joints), the needle's pose, the true camera model and the calibration boards' poses.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from planner.frames import inverse, transform
from sim_bridge.camera_model import StereoRig
from sim_bridge.needle import MARKER_GEOMS, NeedleGeometry
from sim_bridge.psm_mjcf import JAW_GEOMS

if TYPE_CHECKING:
    from sim_bridge.world import SimWorld

Array = NDArray[np.float64]


class GroundTruth:
    def __init__(self, world: SimWorld) -> None:
        self._w = world
        self.needle_geometry = NeedleGeometry.from_config(world.cfg.needle)
        self.rig: StereoRig = StereoRig.from_config(world.cfg.camera)
        self.T_world_ws: Array = world.cfg.workspace.T_world_ws.copy()
        m = world.env.sim.model._model
        gprefix = world.env.robots[0].gripper["right"].naming_prefix
        self._jaw_geoms = {m.geom(gprefix + g).id for g in JAW_GEOMS}
        self._needle_geoms = {i for i in range(m.ngeom) if m.geom_bodyid[i] == world.env.needle_body}
        self._marker_geoms = [m.geom(g).id for g in MARKER_GEOMS]

    @property
    def _d(self):  # noqa: ANN202
        self._w.sync_kinematics()
        return self._w.env.sim.data._data

    def _body(self, body_id: int) -> Array:
        d = self._d
        return transform(d.xmat[body_id].reshape(3, 3).copy(), d.xpos[body_id].copy())

    def time(self) -> float:
        return self._w.time

    def T_world_rc(self) -> Array:
        return self._body(self._w.env.rcm_body)

    def T_world_tip(self) -> Array:
        d, s = self._d, self._w.env.tip_site
        return transform(d.site_xmat[s].reshape(3, 3).copy(), d.site_xpos[s].copy())

    def T_rc_tip(self) -> Array:
        return inverse(self.T_world_rc()) @ self.T_world_tip()

    def T_rc_ws(self) -> Array:
        """The paper's ^{rc}T_{ws}, true."""
        return inverse(self.T_world_rc()) @ self.T_world_ws

    def q_true(self) -> Array:
        return self._d.qpos[self._w.env.arm_qpos_adr].copy()

    def jaw_angle(self) -> float:
        return float(self._d.qpos[self._w.env.jaw_qpos_adr].sum())

    def T_world_needle(self) -> Array:
        return self._body(self._w.env.needle_body)

    def T_tip_needle(self) -> Array:
        return inverse(self.T_world_tip()) @ self.T_world_needle()

    def marker_points_world(self) -> Array:
        """(3, 3) marker centres [m] in the world, tip-side first."""
        T = self.T_world_needle()
        return (T[:3, :3] @ self.needle_geometry.marker_points().T).T + T[:3, 3]

    def marker_pixels(self, side: str) -> Array:
        """(3, 2) true projections of the marker centres in the `side` image [px]."""
        return self.rig.project(self.marker_points_world(), side)[0]

    def T_world_camera(self, side: str) -> Array:
        return self.rig.T_world_left if side == "left" else self.rig.T_world_right

    def assistant_holding(self) -> bool:
        return self._w.grasper.is_holding

    def jaw_needle_contacts(self) -> tuple[int, int]:
        """Number of active contacts between the needle and (blade a, blade b)."""
        d = self._d
        a_id, b_id = sorted(self._jaw_geoms)
        n_a = n_b = 0
        for k in range(d.ncon):
            c = d.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            other = g2 if g1 in self._needle_geoms else (g1 if g2 in self._needle_geoms else -1)
            if other == a_id:
                n_a += 1
            elif other == b_id:
                n_b += 1
        return n_a, n_b

    def T_world_board(self, kind: str) -> Array:
        from sim_bridge.scene import EXTRINSIC_BOARD, STEREO_BOARD

        body = STEREO_BOARD if kind == "stereo" else EXTRINSIC_BOARD
        return self._body(self._w.env.sim.model._model.body(body).id)
