"""The bench scene of the paper's Fig. 2, as an MJCF arena: three perpendicular checkerboard planes (/ws),
the needle held by the assistant's grasper, a fixed stereo endoscope with its light, and two calibration
chessboards parked out of view (moved into view in calibration mode).

Checkerboards are built from geoms (a white backing box plus one thin black box per dark square), so every
square edge is exactly where the config says: no texture-coordinate alignment to trust.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.frames import quat_wxyz, transform
from sim_bridge.camera_model import R_OPTICAL_MJCAM, StereoRig
from sim_bridge.config import BoardSpec, SimConfig
from sim_bridge.errors import CameraCannotSeeNeedle
from sim_bridge.grasper import T_needle_grasper, grasper_body, grasper_weld
from sim_bridge.needle import NeedleGeometry, needle_assets, needle_body
from sim_bridge.psm_mjcf import BOARD_BITS, conaffinity

Array = NDArray[np.float64]

LEFT_CAMERA = "endoscope_left"
RIGHT_CAMERA = "endoscope_right"
ENDOSCOPE_LIGHT = "endoscope_light"
STEREO_BOARD = "calib_stereo_board"
EXTRINSIC_BOARD = "calib_extrinsic_board"
# Where the calibration boards wait out of view: behind the endoscope, 5 m away [m].
PARKED_POSITION = (5.0, 5.0, 5.0)
# Thickness of the printed squares above the backing [m]: the backing's top lies this far below the
# printed face, several depth-buffer steps at 0.2 m with `CLIP_NEAR` (20 um did z-fight in Mesa's EGL).
INK_HEIGHT = 1e-4
# Absolute clip planes of every camera [m]: nothing comes closer than 10 mm to the scope, and nothing
# beyond 1 m matters (the parked calibration boards and needle lie beyond it, hidden).
CLIP_NEAR = 0.01
CLIP_FAR = 1.0
# Image margin that the whole needle must keep in both cameras at construction [px].
VIEW_MARGIN_PX = 10.0


def _fmt(values: object) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(values))


@dataclass(frozen=True)
class SceneLayout:
    """What the arena put where (poses the world and the ground truth need)."""

    T_needle_grasper: Array
    T_world_grasper0: Array
    rig: StereoRig


def _board_geoms(parent: ET.Element, prefix: str, T_parent_board: Array, nx: int, ny: int, square: float,
                 x0: float, y0: float, margin: float, thickness: float, collide: bool,
                 tool_collisions: bool = False) -> None:
    """A checkerboard lying in the x-y plane of `T_parent_board`, printed face toward +z AT z = 0.

    Squares span x in [x0 + a s, x0 + (a+1) s], y in [y0 + b s, y0 + (b+1) s]; square (0, 0) is dark.
    Every square (dark and light) is its own box, `INK_HEIGHT` thick, top face at z = 0, side by side with
    no overlap, so corners are exact and no two faces z-fight; the backing (margin, collisions) lies
    beneath them.
    """
    R = T_parent_board[:3, :3]
    q = _fmt(quat_wxyz(R))
    cx, cy = x0 + 0.5 * nx * square, y0 + 0.5 * ny * square
    hx, hy = 0.5 * nx * square + margin, 0.5 * ny * square + margin
    back = T_parent_board @ np.array([cx, cy, -INK_HEIGHT - 0.5 * thickness, 1.0])
    attrs = {"contype": str(BOARD_BITS), "conaffinity": str(conaffinity(BOARD_BITS, tool_collisions))} if collide \
        else {"contype": "0", "conaffinity": "0"}
    ET.SubElement(parent, "geom", name=f"{prefix}_backing", type="box", size=_fmt([hx, hy, 0.5 * thickness]),
                  pos=_fmt(back[:3]), quat=q, material="board_white", group="1", **attrs)
    size = _fmt([0.5 * square, 0.5 * square, 0.5 * INK_HEIGHT])
    for a in range(nx):
        for b in range(ny):
            c = T_parent_board @ np.array([x0 + (a + 0.5) * square, y0 + (b + 0.5) * square, -0.5 * INK_HEIGHT, 1.0])
            ET.SubElement(parent, "geom", name=f"{prefix}_sq_{a}_{b}", type="box", size=size, pos=_fmt(c[:3]),
                          quat=q, material="board_white" if (a + b) % 2 else "board_black", group="1",
                          contype="0", conaffinity="0")


def _workspace(world: ET.Element, cfg: SimConfig) -> None:
    """Three boards meeting at the /ws origin: the floor (z = 0), and the walls x = 0 and y = 0."""
    ws = cfg.workspace
    T = ws.T_world_ws
    n, s, t = ws.squares, ws.square, ws.thickness
    floor = T
    # Wall x = 0: board x along ws y, board y along ws z, face toward +x.
    wall_x = T @ transform(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.zeros(3))
    # Wall y = 0: board x along ws z, board y along ws x, face toward +y.
    wall_y = T @ transform(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), np.zeros(3))
    for name, Tb in (("ws_floor", floor), ("ws_wall_x0", wall_x), ("ws_wall_y0", wall_y)):
        _board_geoms(world, name, Tb, n, n, s, 0.0, 0.0, 0.0, t, collide=True,
                     tool_collisions=cfg.contact.tool_collisions)


def calibration_board_body(name: str, spec: BoardSpec) -> ET.Element:
    """A mocap chessboard whose frame is OpenCV's: origin at the first inner corner, x and y along the
    corner grid (corner (i, j) at (i s, j s, 0)), printed face toward +z."""
    body = ET.Element("body", name=name, mocap="true", pos=_fmt(PARKED_POSITION))
    s = spec.square
    _board_geoms(body, name, np.eye(4), spec.squares_x, spec.squares_y, s, -s, -s, spec.margin, spec.thickness,
                 collide=False)
    return body


def _cameras(world: ET.Element, cfg: SimConfig, rig: StereoRig) -> None:
    cam = cfg.camera
    for name, T in ((LEFT_CAMERA, rig.T_world_left), (RIGHT_CAMERA, rig.T_world_right)):
        ET.SubElement(world, "camera", name=name, mode="fixed", pos=_fmt(T[:3, 3]),
                      quat=_fmt(quat_wxyz(T[:3, :3] @ R_OPTICAL_MJCAM)), fovy=_fmt([math.degrees(cam.fovy)]))
    mid = 0.5 * (rig.T_world_left[:3, 3] + rig.T_world_right[:3, 3])
    light = cam.light
    ET.SubElement(world, "light", name=ENDOSCOPE_LIGHT, mode="fixed", pos=_fmt(mid),
                  dir=_fmt(rig.T_world_left[:3, 2]), directional="false", castshadow="false",
                  diffuse=_fmt([light.diffuse] * 3), specular=_fmt([light.specular] * 3),
                  ambient="0 0 0", attenuation="1 0 0", cutoff=_fmt([light.cutoff_deg]), exponent="1")


def check_needle_in_view(cfg: SimConfig, rig: StereoRig, geometry: NeedleGeometry) -> None:
    """Raise `CameraCannotSeeNeedle` naming ``camera.pose`` unless the whole needle is in both images."""
    pts = np.array([geometry.point(f) for f in np.linspace(0.0, 1.0, 13)])
    T = cfg.needle.T_world_needle
    p_world = (T[:3, :3] @ pts.T).T + T[:3, 3]
    if not rig.in_view(p_world, VIEW_MARGIN_PX):
        uv, z = rig.project(p_world, "left")
        raise CameraCannotSeeNeedle(
            "camera.pose", {"position": rig.T_world_left[:3, 3].round(4).tolist(),
                            "needle_pixels_left": uv.round(1).tolist()[:3], "depth_m": z.round(4).tolist()[:3]},
            f"a pose from which the whole needle is inside both {cfg.camera.width}x{cfg.camera.height} images "
            f"by {VIEW_MARGIN_PX:g} px and in front of the cameras")


def arena_element(cfg: SimConfig) -> tuple[ET.Element, SceneLayout]:
    """The arena MJCF (``<mujoco>``) and the layout it used."""
    geometry = NeedleGeometry.from_config(cfg.needle)
    rig = StereoRig.from_config(cfg.camera)
    check_needle_in_view(cfg, rig, geometry)
    root = ET.Element("mujoco", model="needle_pickup_bench")
    asset = ET.SubElement(root, "asset")
    for a in needle_assets(cfg.needle):
        asset.append(a)
    ET.SubElement(asset, "material", name="board_white", rgba="0.92 0.92 0.90 1", specular="0.05", shininess="0.0")
    ET.SubElement(asset, "material", name="board_black", rgba="0.05 0.05 0.05 1", specular="0.05", shininess="0.0")
    ET.SubElement(asset, "material", name="grasper_steel", rgba="0.55 0.56 0.58 1", specular="0.4", shininess="0.4")
    world = ET.SubElement(root, "worldbody")
    _workspace(world, cfg)
    _cameras(world, cfg, rig)
    world.append(needle_body(cfg.needle, cfg.contact, geometry))
    T_ng = T_needle_grasper(cfg.grasper, cfg.needle, geometry)
    T_wg = cfg.needle.T_world_needle @ T_ng
    world.append(grasper_body(cfg.grasper, T_wg, cfg.contact))
    world.append(calibration_board_body(STEREO_BOARD, cfg.calibration.stereo_board))
    world.append(calibration_board_body(EXTRINSIC_BOARD, cfg.calibration.extrinsic_board))
    equality = ET.SubElement(root, "equality")
    equality.append(grasper_weld(cfg.grasper, T_ng))
    ET.SubElement(root, "actuator")
    ET.SubElement(root, "sensor")
    ET.SubElement(root, "tendon")
    ET.SubElement(root, "contact")
    return root, SceneLayout(T_needle_grasper=T_ng, T_world_grasper0=T_wg, rig=rig)
